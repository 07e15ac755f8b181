//! Config text → resolved text (with `--set` overrides) and errors that point at a line.
//!
//! serde's errors from `toml` carry a byte span; [`path_at`] turns it into the dotted key with
//! `toml_edit`'s spans, and [`line_of`] finds the line of a dotted key (for the `ParamError`s of
//! the libraries, which carry only the key).
//!
//! ```
//! use hysteron_config::source::{apply_overrides, line_of, Override};
//! let text = "[group]\nname = \"a\"\nrate_hz = 1000\n";
//! let o = Override::parse("group.rate_hz=2000").unwrap();
//! let resolved = apply_overrides(text, &[o]).unwrap();
//! assert!(resolved.contains("rate_hz = 2000"));
//! assert_eq!(line_of(text, "group.rate_hz"), Some(3));
//! ```

use std::fmt;
use std::ops::Range;
use toml_edit::{DocumentMut, Item, Table, Value};

/// Where a config came from, for messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Origin {
    /// A file on disk.
    File(String),
    /// The `configs/default.toml` compiled into the binary.
    Embedded,
}

impl fmt::Display for Origin {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Origin::File(p) => f.write_str(p),
            Origin::Embedded => f.write_str("the embedded default config"),
        }
    }
}

/// An invalid config: exit code 2. Names the key, its value, where it is, and the fix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError {
    /// Dotted key, as in the TOML file (`group.rate_hz`).
    pub key: String,
    /// The offending value as written (empty when the key is missing).
    pub value: String,
    /// Where: `path line N`, `--set key=value`, …
    pub location: String,
    /// What is wrong.
    pub problem: String,
    /// What to do.
    pub fix: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.value.is_empty() {
            write!(f, "invalid config: `{}` ({})", self.key, self.location)?;
        } else {
            write!(
                f,
                "invalid config: `{}` = {} ({})",
                self.key, self.value, self.location
            )?;
        }
        write!(f, "\n  problem: {}\n  fix: {}", self.problem, self.fix)
    }
}

impl std::error::Error for ConfigError {}

/// One `--set key.path=value`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Override {
    /// Dotted path.
    pub key: String,
    /// Value as typed (a TOML value, or a bare word taken as a string).
    pub raw: String,
}

impl Override {
    /// Parse `key.path=value`.
    pub fn parse(arg: &str) -> Result<Override, ConfigError> {
        let Some((k, v)) = arg.split_once('=') else {
            return Err(ConfigError {
                key: arg.to_string(),
                value: String::new(),
                location: format!("--set {arg}"),
                problem: "an override needs the form key.path=value".into(),
                fix: format!("write e.g. --set {arg}=VALUE"),
            });
        };
        let key = k.trim();
        let segments_ok = !key.is_empty()
            && key.split('.').all(|s| {
                !s.is_empty()
                    && s.chars()
                        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
            });
        if !segments_ok {
            return Err(ConfigError {
                key: key.to_string(),
                value: v.to_string(),
                location: format!("--set {arg}"),
                problem: "the key must be a dotted path of bare TOML keys".into(),
                fix: "write e.g. --set group.rate_hz=2000".into(),
            });
        }
        Ok(Override {
            key: key.to_string(),
            raw: v.trim().to_string(),
        })
    }

    /// The value as TOML: anything TOML can parse (numbers, booleans, quoted strings, arrays,
    /// inline tables) is taken as such; a bare word such as `lockstep` is a string.
    pub fn value(&self) -> Value {
        self.raw
            .parse::<Value>()
            .unwrap_or_else(|_| Value::from(self.raw.as_str()))
    }
}

fn set_error(o: &Override, problem: String) -> ConfigError {
    ConfigError {
        key: o.key.clone(),
        value: o.raw.clone(),
        location: format!("--set {}={}", o.key, o.raw),
        problem,
        fix: "set a key inside a table, e.g. --set controller.kind=mrac".into(),
    }
}

/// Apply overrides to `text`; the result is TOML text with the rest of the file unchanged.
pub fn apply_overrides(text: &str, overrides: &[Override]) -> Result<String, ConfigError> {
    if overrides.is_empty() {
        return Ok(text.to_string());
    }
    let mut doc: DocumentMut = text
        .parse()
        .map_err(|e: toml_edit::TomlError| ConfigError {
            key: String::new(),
            value: String::new(),
            location: "config file".into(),
            problem: e.to_string(),
            fix: "fix the TOML syntax".into(),
        })?;
    for o in overrides {
        let segs: Vec<&str> = o.key.split('.').collect();
        let (leaf, parents) = segs.split_last().expect("non-empty key");
        let mut table: &mut Table = doc.as_table_mut();
        for seg in parents {
            // A comment above an inline table's key would end up inside the `[a.b]` header
            // once the table is converted: move it above the header instead.
            let key_prefix = if table.get(seg).is_some_and(|i| i.is_inline_table()) {
                table.key_mut(seg).and_then(|mut k| {
                    let decor = k.leaf_decor_mut();
                    let prefix = decor.prefix().cloned();
                    decor.clear();
                    prefix
                })
            } else {
                None
            };
            let entry = table
                .entry(seg)
                .or_insert_with(|| Item::Table(Table::new()));
            if let Some(v) = entry.as_inline_table_mut() {
                // Convert an inline table in place so we can descend into it.
                let mut t = std::mem::take(v).into_table();
                if let Some(prefix) = key_prefix {
                    t.decor_mut().set_prefix(prefix);
                }
                *entry = Item::Table(t);
            }
            table = match entry {
                Item::Table(t) => t,
                Item::ArrayOfTables(_) => {
                    return Err(set_error(
                        o,
                        format!(
                            "`{seg}` is an array of tables; overriding inside it is not supported"
                        ),
                    ))
                }
                _ => {
                    return Err(set_error(
                        o,
                        format!("`{seg}` is a value, not a table, so it has no key below it"),
                    ))
                }
            };
        }
        match table.get_mut(leaf) {
            Some(Item::Value(v)) => {
                let decor = v.decor().clone();
                *v = o.value();
                *v.decor_mut() = decor;
            }
            Some(Item::Table(_)) | Some(Item::ArrayOfTables(_)) => {
                return Err(set_error(
                    o,
                    format!("`{}` is a table; set one of its keys instead", o.key),
                ))
            }
            _ => {
                table.insert(leaf, Item::Value(o.value()));
            }
        }
    }
    Ok(doc.to_string())
}

fn contains(r: &Option<Range<usize>>, pos: usize) -> bool {
    r.as_ref()
        .is_some_and(|r| r.start <= pos && pos < r.end.max(r.start + 1))
}

fn walk_table(
    t: &Table,
    pos: usize,
    prefix: &mut Vec<String>,
    best: &mut Option<(Vec<String>, usize)>,
) {
    for (k, item) in t.iter() {
        let key_span = t.key(k).and_then(|k| k.span());
        let item_span = item.span();
        let hit_key = contains(&key_span, pos);
        let hit_item = contains(&item_span, pos);
        prefix.push(k.to_string());
        if hit_key || hit_item {
            let width = [key_span.clone(), item_span.clone()]
                .into_iter()
                .flatten()
                .filter(|r| r.start <= pos && pos < r.end.max(r.start + 1))
                .map(|r| r.end - r.start)
                .min()
                .unwrap_or(usize::MAX);
            if best.as_ref().is_none_or(|(p, w)| {
                prefix.len() > p.len() || (prefix.len() == p.len() && width < *w)
            }) {
                *best = Some((prefix.clone(), width));
            }
        }
        walk_item(item, pos, prefix, best);
        prefix.pop();
    }
}

fn walk_value(
    v: &Value,
    pos: usize,
    prefix: &mut Vec<String>,
    best: &mut Option<(Vec<String>, usize)>,
) {
    match v {
        Value::InlineTable(t) => {
            for (k, v2) in t.iter() {
                let key_span = t.key(k).and_then(|k| k.span());
                prefix.push(k.to_string());
                if (contains(&key_span, pos) || contains(&v2.span(), pos))
                    && best.as_ref().is_none_or(|(p, _)| prefix.len() >= p.len())
                {
                    *best = Some((prefix.clone(), 0));
                }
                walk_value(v2, pos, prefix, best);
                prefix.pop();
            }
        }
        Value::Array(a) => {
            for (i, v2) in a.iter().enumerate() {
                if contains(&v2.span(), pos) {
                    let last = prefix.pop().unwrap_or_default();
                    prefix.push(format!("{last}[{i}]"));
                    if best.as_ref().is_none_or(|(p, _)| prefix.len() >= p.len()) {
                        *best = Some((prefix.clone(), 0));
                    }
                    walk_value(v2, pos, prefix, best);
                    prefix.pop();
                    prefix.push(last);
                }
            }
        }
        _ => {}
    }
}

fn walk_item(
    item: &Item,
    pos: usize,
    prefix: &mut Vec<String>,
    best: &mut Option<(Vec<String>, usize)>,
) {
    match item {
        Item::Table(t) => walk_table(t, pos, prefix, best),
        Item::Value(v) => walk_value(v, pos, prefix, best),
        Item::ArrayOfTables(a) => {
            for (i, t) in a.iter().enumerate() {
                let last = prefix.pop().unwrap_or_default();
                prefix.push(format!("{last}[{i}]"));
                if contains(&t.span(), pos)
                    && best.as_ref().is_none_or(|(p, _)| prefix.len() >= p.len())
                {
                    *best = Some((prefix.clone(), usize::MAX));
                }
                walk_table(t, pos, prefix, best);
                prefix.pop();
                prefix.push(last);
            }
        }
        Item::None => {}
    }
}

/// The dotted key whose key or value contains byte `pos` of `text` (innermost wins).
pub fn path_at(text: &str, pos: usize) -> Option<String> {
    let doc = toml_edit::Document::parse(text).ok()?;
    let mut best = None;
    walk_table(doc.as_table(), pos, &mut Vec::new(), &mut best);
    best.map(|(p, _)| p.join("."))
}

/// Line (1-based) of byte `pos`.
pub fn line_at(text: &str, pos: usize) -> usize {
    text[..pos.min(text.len())].matches('\n').count() + 1
}

fn lookup<'a>(
    doc: &'a toml_edit::Document<&str>,
    key: &str,
) -> Option<(Option<Range<usize>>, &'a Item)> {
    let mut table: &Table = doc.as_table();
    let segs: Vec<&str> = key.split('.').collect();
    let mut found = None;
    for (i, seg) in segs.iter().enumerate() {
        let (name, index) = match seg.split_once('[') {
            Some((n, rest)) => (n, rest.trim_end_matches(']').parse::<usize>().ok()),
            None => (*seg, None),
        };
        let (k, item) = table.get_key_value(name)?;
        let mut span = k.span();
        if let (Some(ix), Item::ArrayOfTables(a)) = (index, item) {
            let t = a.get(ix)?;
            span = t.span().or(span);
            found = Some((span, item));
            table = t;
            continue;
        }
        found = Some((span, item));
        if i + 1 < segs.len() {
            match item {
                Item::Table(t) => table = t,
                Item::Value(Value::InlineTable(t)) => {
                    // Inline tables: finish the lookup there.
                    let rest = &segs[i + 1..];
                    let mut cur = t;
                    for (j, s) in rest.iter().enumerate() {
                        let (_, vv) = cur.get_key_value(s)?;
                        if j + 1 == rest.len() {
                            return Some((vv.span(), item));
                        }
                        cur = vv.as_inline_table()?;
                    }
                    return None;
                }
                _ => return None,
            }
        }
    }
    found
}

/// Line (1-based) of the dotted `key` in `text`, or of its nearest existing parent table.
pub fn line_of(text: &str, key: &str) -> Option<usize> {
    let doc = toml_edit::Document::parse(text).ok()?;
    let mut k = key.to_string();
    loop {
        if let Some((span, _)) = lookup(&doc, &k) {
            return span.map(|s| line_at(text, s.start));
        }
        match k.rfind('.') {
            Some(i) => k.truncate(i),
            None => return None,
        }
    }
}

/// The value of the dotted `key` as written in `text` (trimmed), if present.
pub fn value_text(text: &str, key: &str) -> Option<String> {
    let doc = toml_edit::Document::parse(text).ok()?;
    let (_, item) = lookup(&doc, key)?;
    match item {
        Item::Value(v) => Some(v.to_string().trim().to_string()),
        Item::Table(_) => Some(format!("[{key}]")),
        _ => None,
    }
}

/// True when `key` is present in `text`.
pub fn has_key(text: &str, key: &str) -> bool {
    toml_edit::Document::parse(text)
        .ok()
        .is_some_and(|d| lookup(&d, key).is_some())
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "[group]\nname = \"g\"\nrate_hz = 1000\n\n[plant]\nmodel = \"second_order\"\n\n[plant.actuator]\nremanence = 0.3\ninline = { a = 1, b = 2 }\n";

    #[test]
    fn path_of_a_span() {
        let pos = TEXT.find("1000").unwrap();
        assert_eq!(path_at(TEXT, pos).as_deref(), Some("group.rate_hz"));
        let pos = TEXT.find("remanence").unwrap();
        assert_eq!(
            path_at(TEXT, pos).as_deref(),
            Some("plant.actuator.remanence")
        );
        let pos = TEXT.find("b = 2").unwrap();
        assert_eq!(
            path_at(TEXT, pos).as_deref(),
            Some("plant.actuator.inline.b")
        );
    }

    #[test]
    fn line_of_keys_and_parents() {
        assert_eq!(line_of(TEXT, "group.rate_hz"), Some(3));
        assert_eq!(line_of(TEXT, "plant.actuator.remanence"), Some(9));
        // a missing key is reported at its table
        assert_eq!(line_of(TEXT, "plant.actuator.missing"), Some(8));
        assert_eq!(line_of(TEXT, "nothing.at.all"), None);
        assert_eq!(value_text(TEXT, "group.rate_hz").as_deref(), Some("1000"));
    }

    #[test]
    fn overrides_replace_insert_and_type() {
        let o = [
            Override::parse("group.rate_hz=2000").unwrap(),
            Override::parse("group.mode=lockstep").unwrap(),
            Override::parse("plant.noise.seed=7").unwrap(),
            Override::parse("plant.actuator.inline.a=5").unwrap(),
        ];
        let r = apply_overrides(TEXT, &o).unwrap();
        let v: toml::Value = toml::from_str(&r).unwrap();
        assert_eq!(v["group"]["rate_hz"].as_integer(), Some(2000));
        assert_eq!(v["group"]["mode"].as_str(), Some("lockstep"));
        assert_eq!(v["plant"]["noise"]["seed"].as_integer(), Some(7));
        assert_eq!(v["plant"]["actuator"]["inline"]["a"].as_integer(), Some(5));
        assert_eq!(v["plant"]["actuator"]["inline"]["b"].as_integer(), Some(2));
    }

    #[test]
    fn bad_overrides_are_config_errors() {
        assert!(Override::parse("group.rate_hz").is_err());
        assert!(Override::parse("=3").is_err());
        assert!(Override::parse("a..b=3").is_err());
        let o = [Override::parse("group.name.x=1").unwrap()];
        let e = apply_overrides(TEXT, &o).unwrap_err();
        assert_eq!(e.key, "group.name.x");
        let o = [Override::parse("plant=1").unwrap()];
        assert!(apply_overrides(TEXT, &o).is_err());
    }

    #[test]
    fn a_comment_above_an_overridden_inline_table_stays_a_comment() {
        let text = "[r]\na = { x = 1 }\n# about b\nb = { x = 2, y = 3 }\n";
        let o = [Override::parse("r.b.x=5").unwrap()];
        let out = apply_overrides(text, &o).unwrap();
        let v: toml::Table = toml::from_str(&out).unwrap_or_else(|e| panic!("{e}:\n{out}"));
        assert_eq!(v["r"]["b"]["x"].as_integer(), Some(5));
        assert_eq!(v["r"]["b"]["y"].as_integer(), Some(3));
        assert!(out.contains("# about b"), "{out}");
    }
}
