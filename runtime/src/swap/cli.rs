//! `hysteron swap [--group NAME] --controller KIND [--set key.path=value]...`: ask the
//! launcher of a running group to swap its controller process, wait for the outcome.
//!
//! Exit codes: 0 the new controller drives and the old one was stopped; 1 the swap was
//! abandoned or rolled back (the old controller kept or took back the plant) or the run ended
//! first; 2 the request was refused (invalid kind, override, option); 3 the group is not
//! running or did not answer.

use super::channel::{self, ExchangeSub, Services};
use super::config::{Fault, HandoverMode, SwapSpec};
use super::messages::{Exchange, MsgKind, Outcome};
use super::record::SwapRecord;
use crate::clock::now_ns;
use crate::samples::Sample;
use controllers::ControllerKind;
use std::time::{Duration, Instant};

/// Exit code: confirmed.
pub const EXIT_OK: u8 = 0;
/// Exit code: abandoned, rolled back or interrupted.
pub const EXIT_ABANDONED: u8 = 1;
/// Exit code: refused.
pub const EXIT_REFUSED: u8 = 2;
/// Exit code: no such group, no answer.
pub const EXIT_UNREACHABLE: u8 = 3;

fn parse_kind(s: &str) -> Result<ControllerKind, String> {
    toml::Value::String(s.to_string()).try_into().map_err(|_| {
        format!("unknown controller kind {s:?}; use one of: mrac, l1, pi, backstepping, open_loop, external")
    })
}

fn parse_handover(s: &str) -> Result<HandoverMode, String> {
    toml::Value::String(s.to_string())
        .try_into()
        .map_err(|_| format!("unknown handover {s:?}; use one of: auto, import, shadow"))
}

/// Arguments of `hysteron swap`.
#[derive(Debug, Clone, clap::Args)]
pub struct SwapArgs {
    /// Group of the running `hysteron up` (its group.name).
    #[arg(long, default_value = "default")]
    pub group: String,
    /// Kind of the new controller: mrac, l1, pi, backstepping, open_loop, external (runs the config's controller.command).
    #[arg(long, value_parser = parse_kind)]
    pub controller: ControllerKind,
    /// Override a key of the new controller's table, e.g. --set controller.l1.adaptation_gain=2e4.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// auto (import for the same kind, shadow otherwise), import or shadow.
    #[arg(long, value_parser = parse_handover)]
    pub handover: Option<HandoverMode>,
    /// Shadow warm-up, periods (another kind).
    #[arg(long)]
    pub shadow_periods: Option<u32>,
    /// Periods the imported controller's commands are checked before it drives.
    #[arg(long)]
    pub verify_periods: Option<u32>,
    /// Periods the new controller drives before the old process is stopped.
    #[arg(long)]
    pub confirm_periods: Option<u32>,
    /// Deadlines in a row the new controller may miss before it is abandoned.
    #[arg(long)]
    pub max_misses: Option<u32>,
    /// Limit of the whole handover, s.
    #[arg(long)]
    pub timeout: Option<f64>,
    /// Print the swap record as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Ask the group's Zenoh bridge at this endpoint (tcp/<host>:<port>) instead of a local
    /// launcher.
    #[command(flatten)]
    pub remote: crate::remote_cmd::RemoteArgs,
    /// Test aid: make the new controller fail from its N-th command on (crash_at_start:0,
    /// nan:N, inf:N, stall:N, late:N[:FRACTION], stale_seq:N, duplicate:N).
    #[arg(long, hide = true)]
    pub fault: Option<String>,
}

impl SwapArgs {
    /// The spec sent to the launcher.
    pub fn spec(&self) -> Result<SwapSpec, String> {
        let mut s = SwapSpec::live(self.controller);
        s.overrides = self.sets.clone();
        if let Some(h) = self.handover {
            s.handover = h;
        }
        if let Some(v) = self.shadow_periods {
            s.shadow_periods = v;
        }
        if let Some(v) = self.verify_periods {
            s.verify_periods = v;
        }
        if let Some(v) = self.confirm_periods {
            s.confirm_periods = v;
        }
        if let Some(v) = self.max_misses {
            s.max_misses = v;
        }
        if let Some(v) = self.timeout {
            s.timeout_s = v;
        }
        if let Some(f) = &self.fault {
            s.fault = Some(Fault::decode(f).ok_or_else(|| format!("bad --fault {f:?}"))?);
        }
        Ok(s)
    }
}

/// Run `hysteron swap`; returns the exit code.
pub fn run(args: &SwapArgs) -> u8 {
    crate::transport::quiet_iceoryx();
    let spec = match args.spec() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("hysteron swap: {e}");
            return EXIT_REFUSED;
        }
    };
    if args.remote.remote.is_some() {
        return crate::remote_cmd::swap(args, &spec);
    }
    let text = match toml::to_string(&spec) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("hysteron swap: cannot encode the request: {e}");
            return EXIT_REFUSED;
        }
    };
    let ep = match channel::endpoint(&args.group, "swap", std::process::id()) {
        Ok(e) => e,
        Err(e) => {
            eprintln!("hysteron swap: {e:#}");
            return EXIT_UNREACHABLE;
        }
    };
    let ports = Services::exchange(&ep, false).and_then(|svc| {
        let sub = channel::exchange_sub(&svc)?;
        let publ = channel::exchange_pub(&svc)?;
        Ok((svc, sub, publ))
    });
    let (_svc, sub, publ) = match ports {
        Ok(p) => p,
        Err(e) => {
            eprintln!("hysteron swap: {e:#}");
            return EXIT_UNREACHABLE;
        }
    };
    let request = now_ns() ^ ((std::process::id() as u64) << 40);
    let mut m = Exchange::new(MsgKind::Request);
    m.request = request;
    m.set_text(&text);
    if !channel::send(&publ, &m) {
        eprintln!(
            "hysteron swap: cannot send the request to group {:?}",
            args.group
        );
        return EXIT_UNREACHABLE;
    }
    wait_for_result(args, &spec, &sub, request)
}

/// Wait for the launcher's answers to `request`: ACCEPTED (said on stderr), then RESULT.
fn wait_for_result(args: &SwapArgs, spec: &SwapSpec, sub: &ExchangeSub, request: u64) -> u8 {
    // The launcher answers within a few ms; the handover itself may take the warm-up, the
    // confirmation and the time-out.
    let accept_by = Instant::now() + Duration::from_secs(5);
    let result_by = Instant::now() + Duration::from_secs_f64(spec.timeout_s + 15.0);
    let mut accepted = false;
    loop {
        while let Ok(Some(r)) = sub.receive() {
            if !r.layout_ok() || r.request != request {
                continue;
            }
            match r.kind() {
                Ok(MsgKind::Accepted) => {
                    accepted = true;
                    if !args.json {
                        eprintln!(
                            "hysteron swap: swap {} started: new {} controller, instance {}",
                            r.swap_id,
                            spec.controller.name(),
                            r.to_id
                        );
                    }
                }
                Ok(MsgKind::Result) => return report(args, &r),
                _ => {}
            }
        }
        let now = Instant::now();
        if (!accepted && now > accept_by) || now > result_by {
            eprintln!(
                "hysteron swap: no answer from group {:?} ({}); see `hysteron status`",
                args.group,
                if accepted {
                    "the handover did not end in time"
                } else {
                    "is its launcher running?"
                }
            );
            return EXIT_UNREACHABLE;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// A field of the swap record as the console shows it: `–` for none, JSON text otherwise.
fn shown<T: serde::Serialize>(x: &Option<T>) -> String {
    x.as_ref().map_or_else(
        || "–".to_string(),
        |v| serde_json::to_string(v).unwrap_or_default(),
    )
}

fn report(args: &SwapArgs, r: &Exchange) -> u8 {
    report_outcome(args, r.outcome().ok(), r.text())
}

/// Say a swap's result — its outcome (`None`: a code this version does not know) and the
/// launcher's text, the swap record as JSON or the reason — as `hysteron swap` does, locally
/// or through a bridge; returns the exit code.
pub fn report_outcome(args: &SwapArgs, outcome: Option<Outcome>, text: &str) -> u8 {
    // An outcome code this version does not know is said as "unknown" (and exits as an
    // abandoned swap): the old controller is the one known to drive.
    let label = outcome.map_or("unknown", Outcome::label);
    if outcome == Some(Outcome::Refused) {
        eprintln!("hysteron swap: refused: {text}");
        return EXIT_REFUSED;
    }
    // The launcher sends the record as JSON; a text that is not one is the reason itself.
    let rec: Option<SwapRecord> = serde_json::from_str(text).ok();
    if args.json {
        let v = match &rec {
            Some(rec) => serde_json::to_value(rec).unwrap_or_default(),
            None => serde_json::json!({"outcome": label, "reason": text}),
        };
        println!("{v}");
    }
    if outcome == Some(Outcome::Confirmed) {
        if !args.json {
            let none = || "–".to_string();
            let (from, to, at_seq, handover_us, jump, misses_during) = match &rec {
                Some(r) => (
                    r.from.clone(),
                    r.to.clone(),
                    shown(&r.at_seq),
                    shown(&r.handover_us),
                    shown(&r.jump),
                    r.misses_during.to_string(),
                ),
                None => (none(), none(), none(), none(), none(), none()),
            };
            println!(
                "hysteron swap: {from} → {to} confirmed: switched at seq {at_seq}, handover {handover_us} µs, jump {jump} V/m, misses during {misses_during}"
            );
        }
        EXIT_OK
    } else {
        let why = rec.map_or_else(|| text.to_string(), |rec| rec.reason);
        eprintln!("hysteron swap: {label}: {why}");
        EXIT_ABANDONED
    }
}
