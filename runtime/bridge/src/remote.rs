//! The remote side of `hysteron status --remote`, `hysteron swap --remote` and
//! `hysteron stop --remote`: a Zenoh client of one endpoint that queries the bridges it reaches.

use crate::keys::{self, key};
use crate::session::{self, Credentials};
use crate::BridgeError;
use hysteron_config::swap::SwapSpec;
use serde_json::Value;
use std::time::Duration;
use zenoh::query::{ConsolidationMode, QueryTarget};
use zenoh::Wait;

/// One answer of a bridge: its JSON, and whether it came as a reply or an error reply.
#[derive(Debug, Clone, PartialEq)]
pub struct Answer {
    /// The payload (`{"group": …, …}`).
    pub json: Value,
    /// False for an error reply (refused, unreachable).
    pub ok: bool,
}

/// A client session to one endpoint.
pub struct Remote {
    session: zenoh::Session,
    endpoint: String,
}

impl Remote {
    /// Connect to `endpoint` (`tcp/<host>:<port>`); fails when nothing answers there.
    pub fn connect(endpoint: &str, creds: &Credentials) -> Result<Remote, BridgeError> {
        let c = session::client_config(endpoint, creds)?;
        let session = session::open(c, &format!("client of {endpoint}"))?;
        Ok(Remote {
            session,
            endpoint: endpoint.to_string(),
        })
    }

    /// Query `selector` with an optional JSON payload; every answer within `timeout`.
    fn query(
        &self,
        selector: &str,
        payload: Option<String>,
        timeout: Duration,
    ) -> Result<Vec<Answer>, BridgeError> {
        let mut get = self
            .session
            .get(selector)
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(timeout);
        if let Some(p) = payload {
            get = get.payload(p);
        }
        let replies = get.wait().map_err(|e| BridgeError::Zenoh {
            op: format!("query {selector} at {}", self.endpoint),
            detail: e.to_string(),
        })?;
        let mut out = Vec::new();
        while let Ok(r) = replies.recv() {
            let (bytes, ok) = match r.result() {
                Ok(s) => (s.payload().try_to_string().map(|s| s.into_owned()), true),
                Err(e) => (e.payload().try_to_string().map(|s| s.into_owned()), false),
            };
            let text = bytes.unwrap_or_default();
            let json = serde_json::from_str(&text).unwrap_or(Value::String(text));
            out.push(Answer { json, ok });
        }
        Ok(out)
    }

    /// The status of `group`, or of every group whose bridge is reachable (`None`).
    pub fn status(&self, group: Option<&str>) -> Result<Vec<Answer>, BridgeError> {
        let mut v = self.query(
            &key(group.unwrap_or("*"), keys::STATUS),
            None,
            Duration::from_secs(3),
        )?;
        v.sort_by(|a, b| {
            a.json["group"]
                .to_string()
                .cmp(&b.json["group"].to_string())
        });
        Ok(v)
    }

    /// A live swap of `group`'s controller; the launcher's answer (or `None`: no bridge of
    /// that group answered).
    pub fn swap(&self, group: &str, spec: &SwapSpec) -> Result<Option<Answer>, BridgeError> {
        let payload =
            serde_json::to_string(spec).map_err(|e| BridgeError::Config(e.to_string()))?;
        let timeout = Duration::from_secs_f64(spec.timeout_s.max(0.0) + 25.0);
        Ok(self
            .query(&key(group, keys::SWAP), Some(payload), timeout)?
            .into_iter()
            .next())
    }

    /// Stop `group` as Ctrl-C does; its bridge's answer (or `None`).
    pub fn stop(&self, group: &str) -> Result<Option<Answer>, BridgeError> {
        Ok(self
            .query(&key(group, keys::STOP), None, Duration::from_secs(3))?
            .into_iter()
            .next())
    }
}
