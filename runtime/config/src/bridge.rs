//! `[bridge]`: a group's Zenoh bridge, a process the launcher starts and supervises beside
//! the loop. It republishes what the recorder reads under `hysteron/<group>/…` and answers
//! `status`, `swap` and `stop` queries. Absent (or `enabled = false`): no bridge runs.
//!
//! ```toml
//! [bridge]
//! zenoh = { mode = "peer", listen = ["tcp/127.0.0.1:7447"], connect = [] }
//! trace_every = 1          # publish every trace row (10: every tenth)
//! # allow_commands = true  # default: on when every listen endpoint is loopback
//! # auth = { user = "lab", password_file = "/etc/hysteron/pw", dictionary_file = "/etc/hysteron/users" }
//! ```
//!
//! Access rules, checked here so a bad table fails before any process starts: the bridge
//! listens on loopback unless told otherwise; swap and stop queries are refused when
//! `allow_commands = false`, and — when `allow_commands` is not written — whenever an endpoint
//! it listens on is not a loopback address.

use plant::ParamError;
use serde::{Deserialize, Serialize};

/// `[bridge]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// Run a bridge (a written `[bridge]` table is on unless this says false).
    pub enabled: bool,
    /// The Zenoh session: mode, listen and connect endpoints.
    pub zenoh: ZenohConfig,
    /// Serve `swap` and `stop`; `None`: on exactly when every listen endpoint is loopback.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub allow_commands: Option<bool>,
    /// Publish every N-th trace row (1: all of them). Parameter updates, events and the
    /// summary are never decimated.
    pub trace_every: u32,
    /// How often the status is published, ms (queries are answered at any time).
    pub status_interval_ms: u32,
    /// Zenoh's user/password authentication of every link; `None`: none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub auth: Option<Auth>,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        BridgeConfig {
            enabled: true,
            zenoh: ZenohConfig::default(),
            allow_commands: None,
            trace_every: 1,
            status_interval_ms: 1000,
            auth: None,
        }
    }
}

/// `[bridge.zenoh]`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohConfig {
    /// `peer` (default), `client` or `router`.
    pub mode: String,
    /// Endpoints to listen on, `tcp/<host>:<port>`.
    pub listen: Vec<String>,
    /// Endpoints to connect to (a router, another peer).
    pub connect: Vec<String>,
}

/// Zenoh's default port on loopback.
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

impl Default for ZenohConfig {
    fn default() -> Self {
        ZenohConfig {
            mode: "peer".into(),
            listen: vec![DEFAULT_LISTEN.into()],
            connect: Vec::new(),
        }
    }
}

/// `[bridge.auth]`: Zenoh's `usrpwd` authentication. Both ends of a link must present a
/// user and password found in the other's dictionary file (`user:password` per line).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Auth {
    /// The user this bridge presents.
    pub user: String,
    /// A file holding its password (first line), so the config holds no secret.
    pub password_file: String,
    /// The `user:password` lines this bridge accepts from its peers.
    pub dictionary_file: String,
}

/// The transport schemes this build of the bridge speaks.
pub const SCHEMES: [&str; 1] = ["tcp"];

/// The host of a `tcp/<host>:<port>` endpoint (brackets of an IPv6 address removed), or why
/// it is not one.
pub fn endpoint_host(ep: &str) -> Result<&str, String> {
    let Some((scheme, addr)) = ep.split_once('/') else {
        return Err("an endpoint is <scheme>/<host>:<port>, e.g. tcp/127.0.0.1:7447".into());
    };
    if !SCHEMES.contains(&scheme) {
        return Err(format!(
            "this build speaks only {}: give tcp/<host>:<port>",
            SCHEMES.join(", ")
        ));
    }
    // Zenoh appends link settings after `#`; the address is what precedes them.
    let addr = addr.split(['#', '?']).next().unwrap_or(addr);
    let Some((host, port)) = addr.rsplit_once(':') else {
        return Err("the address needs a port: tcp/<host>:<port>".into());
    };
    if port.parse::<u16>().is_err() {
        return Err(format!("port {port:?} is not a number within 0..65535"));
    }
    let host = host.trim_start_matches('[').trim_end_matches(']');
    if host.is_empty() {
        return Err("the address needs a host: tcp/<host>:<port>".into());
    }
    Ok(host)
}

/// True for `localhost`, 127.0.0.0/8 and `::1`.
pub fn is_loopback(host: &str) -> bool {
    if host == "localhost" {
        return true;
    }
    host.parse::<std::net::IpAddr>()
        .is_ok_and(|ip| ip.is_loopback())
}

impl BridgeConfig {
    /// Whether swap and stop queries are served (see the module's access rules).
    pub fn commands_allowed(&self) -> bool {
        self.allow_commands.unwrap_or_else(|| {
            self.zenoh
                .listen
                .iter()
                .all(|ep| endpoint_host(ep).is_ok_and(is_loopback))
        })
    }

    /// Mode, endpoints, decimation and the auth files' presence.
    pub fn validate(&self) -> Result<(), ParamError> {
        if !["peer", "client", "router"].contains(&self.zenoh.mode.as_str()) {
            return Err(ParamError::new(
                "bridge.zenoh.mode",
                format!("{:?}", self.zenoh.mode),
                "give \"peer\", \"client\" or \"router\"",
            ));
        }
        for (key, eps) in [
            ("bridge.zenoh.listen", &self.zenoh.listen),
            ("bridge.zenoh.connect", &self.zenoh.connect),
        ] {
            for ep in eps.iter() {
                endpoint_host(ep).map_err(|fix| ParamError::new(key, format!("{ep:?}"), fix))?;
            }
        }
        if self.zenoh.mode == "client" && self.zenoh.connect.is_empty() {
            return Err(ParamError::new(
                "bridge.zenoh.connect",
                "[]",
                "a client must connect to a router or peer: give connect = [\"tcp/<host>:<port>\"], or mode = \"peer\"",
            ));
        }
        if self.trace_every == 0 {
            return Err(ParamError::new(
                "bridge.trace_every",
                0,
                "give 1 (every row) or more (every N-th row)",
            ));
        }
        if self.status_interval_ms == 0 {
            return Err(ParamError::new(
                "bridge.status_interval_ms",
                0,
                "give the status period in ms, e.g. 1000",
            ));
        }
        if let Some(a) = &self.auth {
            if a.user.is_empty() {
                return Err(ParamError::new(
                    "bridge.auth.user",
                    "\"\"",
                    "give the user this bridge presents",
                ));
            }
            for (key, path) in [
                ("bridge.auth.password_file", &a.password_file),
                ("bridge.auth.dictionary_file", &a.dictionary_file),
            ] {
                if let Err(e) = std::fs::metadata(path) {
                    return Err(ParamError::new(
                        key,
                        format!("{path:?}"),
                        format!("cannot read it ({e}): give the path of a readable file"),
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_are_on_for_loopback_and_off_elsewhere_unless_written() {
        let mut b = BridgeConfig::default();
        assert!(b.commands_allowed());
        b.zenoh.listen = vec!["tcp/[::1]:7447".into(), "tcp/localhost:1".into()];
        assert!(b.commands_allowed());
        b.zenoh.listen.push("tcp/0.0.0.0:7447".into());
        assert!(!b.commands_allowed());
        b.allow_commands = Some(true);
        assert!(b.commands_allowed());
        b.zenoh.listen = vec![DEFAULT_LISTEN.into()];
        b.allow_commands = Some(false);
        assert!(!b.commands_allowed());
    }

    #[test]
    fn endpoints_are_checked() {
        assert_eq!(endpoint_host("tcp/127.0.0.1:7447"), Ok("127.0.0.1"));
        assert_eq!(endpoint_host("tcp/[::1]:7447#iface=lo"), Ok("::1"));
        assert!(endpoint_host("udp/127.0.0.1:7447").is_err());
        assert!(endpoint_host("tcp/127.0.0.1").is_err());
        assert!(endpoint_host("127.0.0.1:7447").is_err());
        let mut b = BridgeConfig::default();
        b.zenoh.connect = vec!["tcp/host".into()];
        assert_eq!(b.validate().unwrap_err().key, "bridge.zenoh.connect");
        b.zenoh.connect.clear();
        b.trace_every = 0;
        assert_eq!(b.validate().unwrap_err().key, "bridge.trace_every");
    }
}
