//! The record in other tools' formats, judged by readers that are not ours: `trace.mcap` read
//! by the `mcap` Python package from the registry, the live view by a WebSocket client written
//! here against the published foxglove.websocket.v1 spec (Python `websockets`: connect with
//! the subprotocol, read `advertise`, send `subscribe`, parse the binary message frames), and
//! the file a SIGKILLed launcher leaves, read by the package's streaming reader.
//!
//! The set-up makes its own virtual environment under the target directory, once per test
//! binary; without `python3`, `venv` or the registry the tests print why and pass without
//! running (they test what only a Python reader can tell).

mod common;
use common::{base_sets, group, hysteron, show, summary, tempdir, up, wait_rows};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

/// The readers, pinned so a new release cannot change what the tests judge.
const PACKAGES: &[&str] = &["mcap==1.6.0", "websockets==17.4"];

/// One realtime run at a time in this binary: they share the two cores.
static REALTIME: Mutex<()> = Mutex::new(());

fn python() -> Option<PathBuf> {
    static PYTHON: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    match PYTHON.get_or_init(|| common::python_venv("mcap-venv", PACKAGES)) {
        Ok(p) => Some(p.clone()),
        Err(why) => {
            eprintln!("skipping: no Python with the mcap and websockets packages ({why})");
            None
        }
    }
}

/// Reads `trace.mcap` record by record (the streaming reader needs no summary) and finds
/// every row of `trace.csv` in it with equal values. `full`: the file must be complete (its
/// summary read by the indexed reader too) and hold every CSV row; `truncated`: the file ends
/// early, its rows run from 0 without a gap, and at least `min_rows` are there.
const CHECK_ROWS: &str = r#"
import csv, json, math, sys
from mcap.stream_reader import StreamReader
from mcap.records import Channel, Message, Attachment, Footer
from mcap.exceptions import EndOfFile

path, csv_path, mode, min_rows = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
topics, rows, params, attachments = {}, {}, 0, []
truncated, footer = False, False
with open(path, "rb") as f:
    try:
        for r in StreamReader(f).records:
            if isinstance(r, Channel):
                topics[r.id] = r.topic
                assert r.message_encoding == "json", r.message_encoding
            elif isinstance(r, Message):
                topic = topics[r.channel_id]
                if topic == "/hysteron/trace":
                    d = json.loads(r.data)
                    assert d["seq"] not in rows, "seq %d twice" % d["seq"]
                    rows[d["seq"]] = (r.log_time, d)
                elif topic == "/hysteron/parameters":
                    params += 1
            elif isinstance(r, Attachment):
                attachments.append(r.name)
            elif isinstance(r, Footer):
                footer = True
    except EndOfFile:
        truncated = True

FLOATS = ["t", "r", "ym", "y", "ydot", "u_d", "v", "u", "sigma"]
INTS = ["controller_id", "parameter_version", "flags"]
def same_float(c, j):
    if c in ("", "NaN", "inf", "-inf"):
        return j is None
    return j is not None and float(c) == float(j)

with open(csv_path) as f:
    table = list(csv.DictReader(f))
if mode == "full":
    assert footer and not truncated, "a complete run's file must end with its footer"
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
        counts = {s.channels[i].topic: n for i, n in s.statistics.channel_message_counts.items()}
    assert counts["/hysteron/trace"] == len(table), (counts, len(table))
    assert "config.toml" in attachments, attachments
    missing = [r["seq"] for r in table if int(r["seq"]) not in rows]
    assert not missing, "rows of trace.csv not in the MCAP: %s" % missing[:10]
else:
    assert truncated and not footer, "the file of a killed launcher has no footer"
    assert sorted(rows) == list(range(len(rows))), "the readable rows have a gap"
    assert len(rows) >= min_rows, "only %d rows readable" % len(rows)

checked, last_time = 0, -1
for r in table:
    seq = int(r["seq"])
    if seq not in rows:
        continue
    log_time, d = rows[seq]
    for k in FLOATS:
        assert same_float(r[k], d[k]), "seq %d %s: csv %r mcap %r" % (seq, k, r[k], d[k])
    for k in INTS:
        assert int(r[k]) == d[k], "seq %d %s: csv %r mcap %r" % (seq, k, r[k], d[k])
    assert (r["missed"] == "1") == d["missed"] and (r["safe_state"] == "1") == d["safe_state"]
    if r["latency_us"] == "":
        assert d["latency_ns"] is None, (seq, d["latency_ns"])
    else:
        assert float(r["latency_us"]) == d["latency_ns"] / 1e3, (seq, r["latency_us"], d["latency_ns"])
    assert log_time >= last_time, "log times go back at seq %d" % seq
    last_time = log_time
    checked += 1
print(json.dumps({"rows": checked, "mcap_rows": len(rows), "csv_rows": len(table),
                  "parameter_updates": params, "attachments": attachments,
                  "truncated": truncated}))
"#;

/// A foxglove.websocket.v1 client: subscribes to the trace channel (and, when it is offered,
/// its 100 Hz thinned channel) once it is advertised and
/// collects `seconds` of message frames (opcode 0x01: u32 subscription id, u64 timestamp, the
/// payload, little-endian).
const WS_CLIENT: &str = r#"
import asyncio, json, struct, sys, time
import websockets

THINNED = "/hysteron/trace/100Hz"

async def main(url, seconds):
    seqs, stamps, thinned, advertised = [], [], [], {}
    # The protocol's first name, and the name the SDK's server speaks it under since.
    offered = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
    async with websockets.connect(url, subprotocols=offered, max_size=None) as ws:
        assert ws.subprotocol in offered, ws.subprotocol
        subprotocol = ws.subprotocol
        info = json.loads(await asyncio.wait_for(ws.recv(), 10))
        assert info["op"] == "serverInfo", info
        end = None
        while end is None or time.monotonic() < end:
            try:
                frame = await asyncio.wait_for(ws.recv(), 10)
            except websockets.ConnectionClosed:
                break  # a replay that ended
            if isinstance(frame, str):
                m = json.loads(frame)
                if m["op"] == "advertise":
                    for c in m["channels"]:
                        advertised[c["topic"]] = c
                    if end is None and "/hysteron/trace" in advertised:
                        subs = [{"id": 7, "channelId": advertised["/hysteron/trace"]["id"]}]
                        # The rate a viewer asks for is the thinned channel it subscribes to.
                        if THINNED in advertised:
                            subs.append({"id": 8, "channelId": advertised[THINNED]["id"]})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                        end = time.monotonic() + seconds
            elif frame[0] == 0x01:
                sub, stamp = struct.unpack_from("<IQ", frame, 1)
                assert sub in (7, 8), sub
                seq = json.loads(frame[13:])["seq"]
                if sub == 7:
                    seqs.append(seq)
                    stamps.append(stamp)
                else:
                    thinned.append(seq)
    c = advertised["/hysteron/trace"]
    span = (stamps[-1] - stamps[0]) / 1e9 if len(stamps) > 1 else 0
    print(json.dumps({
        "messages": len(seqs),
        "first": seqs[0] if seqs else None,
        "last": seqs[-1] if seqs else None,
        "in_order": all(b > a for a, b in zip(seqs, seqs[1:])),
        "stamps_in_order": all(b >= a for a, b in zip(stamps, stamps[1:])),
        "skipped": sum(b - a - 1 for a, b in zip(seqs, seqs[1:])),
        "plant_rate_hz": (len(stamps) - 1) / span if span > 0 else None,
        "encoding": c["encoding"],
        "schema_encoding": c["schemaEncoding"],
        "schema_name": c["schemaName"],
        "topics": sorted(advertised),
        "thinned_messages": len(thinned),
        "thinned_in_order": all(b > a for a, b in zip(thinned, thinned[1:])),
        "thinned_steps": sorted(set(b - a for a, b in zip(thinned, thinned[1:]))),
        "thinned_on_grid": all(q % 10 == 0 for q in thinned),
        "subprotocol": subprotocol,
    }))

asyncio.run(main(sys.argv[1], float(sys.argv[2])))
"#;

fn script(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn check_rows(py: &Path, dir: &Path, out: &Path, mode: &str, min_rows: usize) -> serde_json::Value {
    let s = script(dir, "check_rows.py", CHECK_ROWS);
    let o = Command::new(py)
        .arg(&s)
        .arg(out.join("trace.mcap"))
        .arg(out.join("trace.csv"))
        .arg(mode)
        .arg(min_rows.to_string())
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "the mcap reader disagrees: {}",
        show(&o)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

/// A 2 s lockstep run of the default config into `<dir>/run`.
fn lockstep_run(dir: &Path, name: &str) -> PathBuf {
    let out = dir.join("run");
    let mut sets = base_sets(&group(name), 2.0);
    sets.push("group.mode=lockstep".into());
    let o = up(&out, &sets);
    assert!(o.status.success(), "{}", show(&o));
    out
}

#[test]
fn the_mcap_of_a_lockstep_run_has_every_trace_row_with_equal_values() {
    let Some(py) = python() else { return };
    let dir = tempdir();
    let out = lockstep_run(dir.path(), "mcap-lockstep");
    let r = check_rows(&py, dir.path(), &out, "full", 0);
    eprintln!("{r}");
    assert_eq!(r["rows"], 2000);
    assert!(r["parameter_updates"].as_u64().unwrap() > 0, "{r}");

    // Export writes the same rows for a run folder recorded without an MCAP.
    let mcap = std::fs::read(out.join("trace.mcap")).unwrap();
    std::fs::remove_file(out.join("trace.mcap")).unwrap();
    let o = hysteron()
        .args(["export", "--mcap"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", show(&o));
    let e = check_rows(&py, dir.path(), &out, "full", 0);
    assert_eq!(e["rows"], 2000, "{e}");
    assert_eq!(e["parameter_updates"], r["parameter_updates"], "{e}");
    let exported = std::fs::read(out.join("trace.mcap")).unwrap();
    eprintln!(
        "recorded {} B, exported {} B for 2000 rows",
        mcap.len(),
        exported.len()
    );
}

/// `hysteron up --live 127.0.0.1:0` with its stdout read until the address is printed.
fn spawn_live(out: &Path, sets: &[String]) -> (Child, String) {
    let mut cmd = hysteron();
    cmd.arg("up")
        .arg("--out")
        .arg(out)
        .args(["--live", "127.0.0.1:0"]);
    for s in sets {
        cmd.arg("--set").arg(s);
    }
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut tx = Some(tx);
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if let Some(url) = line
                .strip_prefix("live: ")
                .and_then(|r| r.split_whitespace().next())
            {
                if let Some(tx) = tx.take() {
                    let _ = tx.send(url.to_string());
                }
            }
        }
    });
    let url = rx
        .recv_timeout(Duration::from_secs(30))
        .expect("up --live printed its address");
    (child, url)
}

fn latency_row(out: &Path) -> String {
    let s = summary(out);
    let l = &s["latency_us"]["sensor_to_command"];
    format!(
        "p50 {} p99 {} p99.9 {} max {} µs, misses {}",
        l["p50"], l["p99"], l["p999"], l["max"], s["deadline"]["misses"]
    )
}

#[test]
fn a_foxglove_client_receives_the_trace_in_order_during_a_1khz_realtime_run() {
    let Some(py) = python() else { return };
    let _rt = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempdir();
    let client = script(dir.path(), "ws_client.py", WS_CLIENT);
    let mut rows = Vec::new();
    for (name, with_client) in [("without", false), ("with", true)] {
        let g = group(&format!("mcap-live-{name}"));
        let out = dir.path().join(name);
        let (child, url) = spawn_live(&out, &base_sets(&g, 6.0));
        if with_client {
            let status = hysteron().arg("status").output().unwrap();
            let text = String::from_utf8_lossy(&status.stdout).to_string();
            assert!(text.contains(&url), "status does not show {url}: {text}");
            let o = Command::new(&py)
                .arg(&client)
                .arg(&url)
                .arg("3")
                .output()
                .unwrap();
            assert!(o.status.success(), "client failed: {}", show(&o));
            let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            eprintln!("client: {r}");
            assert_eq!(r["in_order"], true, "{r}");
            assert_eq!(r["stamps_in_order"], true, "{r}");
            assert_eq!(r["encoding"], "json");
            assert_eq!(r["schema_encoding"], "jsonschema");
            assert_eq!(r["schema_name"], "hysteron::TraceRow");
            // 3 s at 1 kHz: every row unless the viewer's queue dropped some (counted).
            assert!(r["messages"].as_u64().unwrap() > 300, "{r}");
            // The 100 Hz channel it asked for as well: every tenth row, in order, at a tenth of
            // the full channel's count (the steps are 10 unless the queue dropped some).
            assert_eq!(r["thinned_in_order"], true, "{r}");
            assert_eq!(r["thinned_on_grid"], true, "{r}");
            let (full, thin) = (
                r["messages"].as_u64().unwrap() as f64,
                r["thinned_messages"].as_u64().unwrap() as f64,
            );
            assert!(thin > 30.0 && (thin / full - 0.1).abs() < 0.03, "{r}");
            assert_eq!(r["thinned_steps"][0], 10, "{r}");
        }
        let o = child.wait_with_output().unwrap();
        assert!(o.status.success(), "{}", show(&o));
        rows.push(format!("{name} a client: {}", latency_row(&out)));
    }
    // Reported, never asserted: the VM's tails move with its load.
    for r in &rows {
        eprintln!("1 kHz realtime, 6 s, sensor → command latency {r}");
    }
}

#[test]
fn a_killed_launcher_leaves_an_mcap_readable_up_to_its_last_chunk() {
    let Some(py) = python() else { return };
    let _rt = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempdir();
    let out = dir.path().join("killed");
    let g = group("mcap-sigkill");
    let mut cmd = hysteron();
    cmd.arg("up").arg("--out").arg(&out);
    for s in base_sets(&g, 30.0) {
        cmd.arg("--set").arg(s);
    }
    let mut child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_rows(&out, 3000);
    let killed_at = Instant::now();
    // SAFETY: signalling a process of this test.
    unsafe { libc::kill(child.id() as i32, libc::SIGKILL) };
    let _ = child.wait();
    // The nodes outlive their launcher: end them too.
    for n in runtime::transport::list_nodes().unwrap_or_default() {
        if n.group == g && n.alive {
            // SAFETY: a node of this test's group.
            unsafe { libc::kill(n.pid, libc::SIGKILL) };
        }
    }
    eprintln!("killed after {:?}", killed_at.elapsed());
    // At least 3 s of rows were recorded; chunks close every second: 1 s of them may be lost.
    let r = check_rows(&py, dir.path(), &out, "truncated", 1500);
    eprintln!("{r}");
    // Our own reader reads it too (what replay serves).
    let (_, msgs) = hysteron_telemetry::replay::read(&out.join("trace.mcap")).unwrap();
    let trace = msgs
        .iter()
        .filter(|m| m.topic == hysteron_telemetry::channels::TRACE_TOPIC)
        .count();
    assert_eq!(trace as u64, r["mcap_rows"].as_u64().unwrap());
}

#[test]
fn replay_serves_a_finished_run_in_order() {
    let Some(py) = python() else { return };
    let dir = tempdir();
    let out = lockstep_run(dir.path(), "mcap-replay");
    let mut child = hysteron()
        .arg("replay")
        .arg(&out)
        .args(["--live", "127.0.0.1:0", "--speed", "2"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let url = lines
        .by_ref()
        .map_while(Result::ok)
        .find_map(|l| {
            l.strip_prefix("replay: ")
                .and_then(|r| r.split_whitespace().next())
                .filter(|u| u.starts_with("ws://"))
                .map(String::from)
        })
        .expect("replay printed its address");
    let client = script(dir.path(), "ws_client.py", WS_CLIENT);
    let o = Command::new(&py)
        .arg(&client)
        .arg(&url)
        .arg("5")
        .output()
        .unwrap();
    assert!(o.status.success(), "client failed: {}", show(&o));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    eprintln!("replay client: {r}");
    assert_eq!(r["in_order"], true, "{r}");
    // The replay waits for the client, which subscribes before the first row.
    assert_eq!(r["first"], 0, "{r}");
    assert_eq!(r["last"], 1999, "{r}");
    let status = child.wait().unwrap();
    assert!(status.success());
}
