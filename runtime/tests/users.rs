//! Several users on one machine, as real processes: a group run by root, then by a second
//! user, then both at once, each seeing only its own groups in `hysteron status`; and an IPC
//! directory owned by someone else is refused with its path and the fix.
//!
//! Needs root (to create the second user with `useradd` and run as it with `runuser`); without
//! it the test says why and returns.

mod common;
use common::{group, hysteron, show};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const ROOT_ENV: &str = "HYSTERON_IPC_ROOT";

/// A system user made for this test, removed (with its IPC files) on drop.
struct TestUser {
    name: String,
    uid: Option<u32>,
}

impl TestUser {
    fn create() -> Result<TestUser, String> {
        // SAFETY: geteuid has no preconditions.
        if unsafe { libc::geteuid() } != 0 {
            return Err("not root: cannot create a second user".into());
        }
        let name = format!("hysteron-test-{}", std::process::id());
        let made = Command::new("useradd")
            .args([
                "--system",
                "--no-create-home",
                "--shell",
                "/usr/sbin/nologin",
            ])
            .arg(&name)
            .output()
            .map_err(|e| format!("useradd cannot run: {e}"))?;
        if !made.status.success() {
            return Err(format!("useradd {name} failed: {}", show(&made)));
        }
        // Until its uid is known, dropping it only removes the user.
        let mut user = TestUser { name, uid: None };
        let id = Command::new("id").arg("-u").arg(&user.name).output();
        let uid: u32 = id
            .ok()
            .and_then(|o| String::from_utf8_lossy(&o.stdout).trim().parse().ok())
            .filter(|&u| u != 0)
            .ok_or_else(|| format!("no uid for {}", user.name))?;
        user.uid = Some(uid);
        Ok(user)
    }
}

impl Drop for TestUser {
    fn drop(&mut self) {
        if let Some(uid) = self.uid {
            remove_ipc_files(uid);
        }
        let _ = Command::new("userdel").arg(&self.name).output();
    }
}

/// The test user's IPC directory and shared memory (never root's: uid 0 is never passed).
fn remove_ipc_files(uid: u32) {
    let _ = std::fs::remove_dir_all(format!("/tmp/hysteron-{uid}"));
    // iceoryx2 leaves its global management segment behind; it carries the user's prefix.
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        let prefix = format!("iox2_{uid}_");
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

/// The binary the second user runs: the test's own when that user can execute it (target/ may
/// sit in a folder it cannot traverse), else a 0755 copy in `dir`.
fn binary_for(user: &TestUser, dir: &Path) -> PathBuf {
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_hysteron"));
    let can = Command::new("runuser")
        .args(["-u", &user.name, "--", "test", "-x"])
        .arg(&bin)
        .status()
        .is_ok_and(|s| s.success());
    if can {
        return bin;
    }
    let copy = dir.join("hysteron");
    std::fs::copy(&bin, &copy).unwrap();
    std::fs::set_permissions(&copy, std::fs::Permissions::from_mode(0o755)).unwrap();
    copy
}

/// `hysteron ARGS` as root (`user` None) or as `user`, with the default IPC location.
fn cmd(user: Option<(&TestUser, &Path)>, dir: &Path, args: &[String]) -> Command {
    let mut c = match user {
        None => hysteron(),
        Some((u, bin)) => {
            let mut c = Command::new("runuser");
            c.args(["-u", &u.name, "--"]).arg(bin);
            c
        }
    };
    c.args(args).current_dir(dir).env_remove(ROOT_ENV);
    c
}

/// `up` of `group` for `duration_s`, into `out` (made writable by whoever runs it).
fn up_args(group: &str, out: &Path, duration_s: f64) -> Vec<String> {
    let mut a = vec!["up".to_string(), "--out".into(), out.display().to_string()];
    for s in [
        format!("group.name={group}"),
        format!("group.duration_s={duration_s}"),
        // Rights do not matter here; the same conditions for both users.
        "group.scheduling.fifo_priority=0".into(),
        "group.scheduling.mlockall=false".into(),
    ] {
        a.push("--set".into());
        a.push(s);
    }
    a
}

fn out_dir(dir: &Path, name: &str, owner: Option<&TestUser>) -> PathBuf {
    let d = dir.join(name);
    std::fs::create_dir(&d).unwrap();
    if let Some(u) = owner {
        std::os::unix::fs::chown(&d, u.uid, u.uid).unwrap();
    }
    // `up` writes into a fresh run folder below.
    d.join("run")
}

fn status(c: Command) -> String {
    let mut c = c;
    let o: Output = c.output().unwrap();
    assert!(o.status.success(), "status failed: {}", show(&o));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn finish(child: Child, who: &str) {
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{who}'s run failed: {}", show(&o));
}

#[test]
fn two_users_run_groups_apart_and_see_only_their_own() {
    let user = match TestUser::create() {
        Ok(u) => u,
        Err(why) => {
            eprintln!("skipped: {why} (the two-user test needs root, useradd and runuser)");
            return;
        }
    };
    let tmp = tempfile::Builder::new()
        .prefix("hysteron-users-")
        .tempdir()
        .unwrap();
    let dir = tmp.path();
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o755)).unwrap();
    let bin = binary_for(&user, dir);
    let as_user = Some((&user, bin.as_path()));
    let st = |who: Option<(&TestUser, &Path)>| status(cmd(who, dir, &["status".into()]));

    // Root first: before, this left /tmp/iceoryx2 0750 and locked every other user out.
    let g_root = group("users-root");
    let o = cmd(None, dir, &up_args(&g_root, &out_dir(dir, "r1", None), 0.3))
        .output()
        .unwrap();
    assert!(o.status.success(), "root's run: {}", show(&o));

    // Then the second user.
    let g_user = group("users-other");
    let out = out_dir(dir, "u1", Some(&user));
    let o = cmd(as_user, dir, &up_args(&g_user, &out, 0.3))
        .output()
        .unwrap();
    assert!(o.status.success(), "second user's run: {}", show(&o));
    assert!(out.join("trace.csv").exists(), "no trace: {}", show(&o));
    let s = st(as_user);
    assert!(s.contains(&format!("uid {}", user.uid.unwrap())), "{s}");

    // Both at once; each status lists its own group and never the other's.
    let (ga, gb) = (group("users-root-2"), group("users-other-2"));
    let spawn = |c: &mut Command| {
        c.stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let a = spawn(&mut cmd(
        None,
        dir,
        &up_args(&ga, &out_dir(dir, "r2", None), 2.0),
    ));
    let b = spawn(&mut cmd(
        as_user,
        dir,
        &up_args(&gb, &out_dir(dir, "u2", Some(&user)), 2.0),
    ));
    let until = Instant::now() + Duration::from_secs(10);
    let (mut seen_a, mut seen_b) = (false, false);
    while !(seen_a && seen_b) && Instant::now() < until {
        let (sa, sb) = (st(None), st(as_user));
        assert!(!sa.contains(&gb), "root sees the other user's group:\n{sa}");
        assert!(!sb.contains(&ga), "the other user sees root's group:\n{sb}");
        assert!(!sb.contains(&g_root), "{sb}");
        seen_a |= sa.contains(&format!("group {ga}"));
        seen_b |= sb.contains(&format!("group {gb}"));
        std::thread::sleep(Duration::from_millis(100));
    }
    finish(a, "root");
    finish(b, "the second user");
    assert!(
        seen_a && seen_b,
        "status never listed both (root {seen_a}, user {seen_b})"
    );

    // An IPC directory of someone else: refused, naming the path and the fix.
    let foreign = dir.join("foreign");
    std::fs::create_dir(&foreign).unwrap();
    std::os::unix::fs::chown(&foreign, user.uid, user.uid).unwrap();
    let o = hysteron()
        .arg("status")
        .env(ROOT_ENV, &foreign)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", show(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains(&foreign.display().to_string()), "{err}");
    assert!(
        err.contains(&format!("owned by uid {}", user.uid.unwrap())),
        "{err}"
    );
    assert!(err.contains(ROOT_ENV), "{err}");
}
