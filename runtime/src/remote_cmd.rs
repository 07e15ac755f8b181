//! `hysteron status --remote ENDPOINT`, `hysteron swap --remote ENDPOINT --group G …` and
//! `hysteron stop --remote ENDPOINT --group G`: the local commands through a group's Zenoh
//! bridge (`[bridge]`), same validation (the launcher's), same output and exit codes.

use crate::swap::cli::{self, SwapArgs};
use crate::swap::messages::Outcome;
use anyhow::{Context, Result};
use hysteron_bridge::remote::{Answer, Remote};
use hysteron_bridge::session::{read_password, Credentials};
use std::path::PathBuf;

/// Where and as whom a remote command connects.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct RemoteArgs {
    /// Go through the group's Zenoh bridge at this endpoint, e.g. tcp/192.168.1.20:7447.
    #[arg(long, value_name = "ENDPOINT")]
    pub remote: Option<String>,
    /// User for the bridge's user/password authentication ([bridge.auth]).
    #[arg(long, requires = "password_file")]
    pub user: Option<String>,
    /// File whose first line is that user's password.
    #[arg(long, requires = "user", value_name = "FILE")]
    pub password_file: Option<PathBuf>,
}

impl RemoteArgs {
    fn connect(&self) -> Result<Remote> {
        let ep = self.remote.as_deref().context("no --remote endpoint")?;
        let password = match &self.password_file {
            Some(p) => Some(read_password(&p.display().to_string())?),
            None => None,
        };
        let creds = Credentials {
            user: self.user.clone(),
            password,
            dictionary_file: None,
        };
        Remote::connect(ep, &creds)
            .with_context(|| format!("cannot reach a hysteron bridge at {ep}"))
    }
}

/// `hysteron status --remote`: the groups whose bridges answer at the endpoint.
pub fn status(args: &RemoteArgs, group: Option<&str>, json: bool) -> Result<String> {
    let answers = args.connect()?.status(group)?;
    let ep = args.remote.as_deref().unwrap_or_default();
    if json {
        let all: Vec<_> = answers.into_iter().map(|a| a.json).collect();
        return Ok(format!("{}\n", serde_json::Value::Array(all)));
    }
    let mut s = String::new();
    if answers.is_empty() {
        // A named group that does not answer is a failure (exit 1), as a swap to it would be;
        // without a name, "none here" is an answer, as the local status gives it.
        if let Some(g) = group {
            anyhow::bail!(
                "no hysteron bridge of group {g} answered at {ep}: is the group running with \
                 [bridge] enabled = true, and does its bridge listen at (or connect to) {ep}? \
                 `hysteron status --remote {ep}` lists the groups that answer there"
            );
        }
        s.push_str(&format!("no hysteron bridge answered at {ep}\n"));
        return Ok(s);
    }
    for a in answers {
        let v = &a.json;
        s.push_str(&format!(
            "group {} (via {ep}; {} controller, {} rows seen)\n",
            v["group"].as_str().unwrap_or("?"),
            v["controller"].as_str().unwrap_or("?"),
            v["trace"]["rows_seen"]
        ));
        for n in v["nodes"].as_array().into_iter().flatten() {
            s.push_str(&format!(
                "  {:<11} instance {:<3} pid {}\n",
                n["role"].as_str().unwrap_or("?"),
                n["instance"].as_u64().unwrap_or(0),
                n["pid"].as_i64().unwrap_or(0)
            ));
        }
        s.push_str(&format!(
            "  {:<11} instance {:<3} pid {}\n",
            "bridge",
            v["bridge"]["instance"].as_u64().unwrap_or(0),
            v["bridge"]["pid"].as_i64().unwrap_or(0)
        ));
    }
    Ok(s)
}

/// The outcome a bridge's answer names (`None`: not a swap outcome this version knows).
fn outcome_of(a: &Answer) -> Option<Outcome> {
    let label = a.json["outcome"].as_str()?;
    (0..32)
        .filter_map(|c| Outcome::try_from(c).ok())
        .find(|o| o.label() == label)
}

/// `hysteron swap --remote`; returns the exit code.
pub fn swap(args: &SwapArgs, spec: &crate::swap::config::SwapSpec) -> u8 {
    let remote = match args.remote.connect() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("hysteron swap: {e:#}");
            return cli::EXIT_UNREACHABLE;
        }
    };
    let answer = match remote.swap(&args.group, spec) {
        Ok(Some(a)) => a,
        Ok(None) => {
            eprintln!(
                "hysteron swap: no bridge of group {:?} answered at {}",
                args.group,
                args.remote.remote.as_deref().unwrap_or_default()
            );
            return cli::EXIT_UNREACHABLE;
        }
        Err(e) => {
            eprintln!("hysteron swap: {e:#}");
            return cli::EXIT_UNREACHABLE;
        }
    };
    match outcome_of(&answer) {
        Some(o) => {
            let text = if answer.json["record"].is_object() {
                answer.json["record"].to_string()
            } else {
                answer.json["reason"]
                    .as_str()
                    .unwrap_or_default()
                    .to_string()
            };
            cli::report_outcome(args, Some(o), &text)
        }
        None => {
            eprintln!(
                "hysteron swap: {}: {}",
                answer.json["outcome"].as_str().unwrap_or("unknown"),
                answer.json["reason"].as_str().unwrap_or_default()
            );
            answer.json["exit_code"]
                .as_u64()
                .map_or(cli::EXIT_UNREACHABLE, |c| c.min(255) as u8)
        }
    }
}

/// `hysteron stop --remote`; returns the exit code (0: the launcher is stopping the group).
pub fn stop(args: &RemoteArgs, group: &str) -> u8 {
    let r = args.connect().and_then(|r| Ok(r.stop(group)?));
    match r {
        Ok(Some(a)) => {
            let code = a.json["exit_code"]
                .as_u64()
                .map_or(cli::EXIT_UNREACHABLE, |c| c.min(255) as u8);
            if a.ok {
                println!(
                    "hysteron stop: group {group} is stopping (launcher pid {})",
                    a.json["launcher_pid"]
                );
            } else {
                eprintln!(
                    "hysteron stop: {}: {}",
                    a.json["outcome"].as_str().unwrap_or("refused"),
                    a.json["reason"].as_str().unwrap_or_default()
                );
            }
            code
        }
        Ok(None) => {
            eprintln!(
                "hysteron stop: no bridge of group {group:?} answered at {}",
                args.remote.as_deref().unwrap_or_default()
            );
            cli::EXIT_UNREACHABLE
        }
        Err(e) => {
            eprintln!("hysteron stop: {e:#}");
            cli::EXIT_UNREACHABLE
        }
    }
}
