//! Zenoh sessions: the bridge's (from `[bridge]`) and a remote command's (one endpoint).
//! Multicast scouting is off in both: a bridge is reached at the endpoints its config names,
//! never discovered, and a remote command talks only to the endpoint it was given.

use crate::BridgeError;
use hysteron_config::bridge::{Auth, BridgeConfig};
use zenoh::Wait;

fn set(c: &mut zenoh::Config, key: &str, json5: &str) -> Result<(), BridgeError> {
    c.insert_json5(key, json5)
        .map_err(|e| BridgeError::Config(format!("{key} = {json5}: {e}")))
}

fn json(v: impl serde::Serialize) -> String {
    serde_json::to_string(&v).expect("plain data encodes")
}

/// The user and password a session presents, with the dictionary it checks peers against.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Credentials {
    /// Presented to the other end.
    pub user: Option<String>,
    /// Its password.
    pub password: Option<String>,
    /// `user:password` lines accepted from the other end (a bridge; a client needs none).
    pub dictionary_file: Option<String>,
}

impl Credentials {
    /// From `[bridge.auth]`: the password is read from its file (first line).
    pub fn from_auth(a: &Auth) -> Result<Self, BridgeError> {
        Ok(Credentials {
            user: Some(a.user.clone()),
            password: Some(read_password(&a.password_file)?),
            dictionary_file: Some(a.dictionary_file.clone()),
        })
    }

    fn apply(&self, c: &mut zenoh::Config) -> Result<(), BridgeError> {
        if let Some(u) = &self.user {
            set(c, "transport/auth/usrpwd/user", &json(u))?;
        }
        if let Some(p) = &self.password {
            set(c, "transport/auth/usrpwd/password", &json(p))?;
        }
        if let Some(d) = &self.dictionary_file {
            set(c, "transport/auth/usrpwd/dictionary_file", &json(d))?;
        }
        Ok(())
    }
}

/// The first line of `path`, without its line end.
pub fn read_password(path: &str) -> Result<String, BridgeError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| BridgeError::Config(format!("cannot read the password file {path}: {e}")))?;
    Ok(text.lines().next().unwrap_or("").to_string())
}

/// The bridge's session config.
pub fn bridge_config(b: &BridgeConfig) -> Result<zenoh::Config, BridgeError> {
    let mut c = zenoh::Config::default();
    set(&mut c, "mode", &json(&b.zenoh.mode))?;
    set(&mut c, "listen/endpoints", &json(&b.zenoh.listen))?;
    set(&mut c, "connect/endpoints", &json(&b.zenoh.connect))?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    if let Some(a) = &b.auth {
        Credentials::from_auth(a)?.apply(&mut c)?;
    }
    Ok(c)
}

/// A remote command's session: a client of `endpoint`, failing at once when it is not there.
pub fn client_config(endpoint: &str, creds: &Credentials) -> Result<zenoh::Config, BridgeError> {
    hysteron_config::bridge::endpoint_host(endpoint)
        .map_err(|why| BridgeError::Config(format!("endpoint {endpoint:?}: {why}")))?;
    let mut c = zenoh::Config::default();
    set(&mut c, "mode", "\"client\"")?;
    set(&mut c, "connect/endpoints", &json([endpoint]))?;
    set(&mut c, "connect/timeout_ms", "3000")?;
    set(&mut c, "connect/exit_on_failure", "true")?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    creds.apply(&mut c)?;
    Ok(c)
}

/// Open a session.
pub fn open(c: zenoh::Config, what: &str) -> Result<zenoh::Session, BridgeError> {
    zenoh::open(c).wait().map_err(|e| BridgeError::Zenoh {
        op: format!("open the Zenoh session ({what})"),
        detail: e.to_string(),
    })
}
