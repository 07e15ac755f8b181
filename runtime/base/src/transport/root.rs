//! Where a user's groups live: one iceoryx2 root directory and one shared-memory prefix per
//! user, so that users of one machine never see, open or clean up each other's files.
//!
//! iceoryx2's default keeps every user's node and service files under one `/tmp/iceoryx2`,
//! created 0750 by whoever ran first, and its shared memory in `/dev/shm` (sticky bit) under
//! one prefix: the second user then fails at once with `InsufficientPermissions`
//! (<https://github.com/eclipse-iceoryx/iceoryx2/issues/862>). Here the root is
//! `/tmp/hysteron-<uid>/iceoryx2/` (both directories created 0700 and owned by the caller) and
//! the prefix `iox2_<uid>_`; `HYSTERON_IPC_ROOT=DIR` puts the root at `DIR/iceoryx2/`, with a
//! prefix that also names `DIR`, so two roots of one user never share a file either.
//!
//! Why `/tmp` and not `$XDG_RUNTIME_DIR`: the processes of one group (and `hysteron status`,
//! `hysteron swap`) must find each other from the uid alone. `XDG_RUNTIME_DIR` is set by a
//! login session only — not under `runuser`, `sudo`, cron or a service — and its directory is
//! removed when the user's last session ends, under a group that may still run.

use std::fs::{self, DirBuilder};
use std::io;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// The environment variable that moves a user's IPC root (tests, admins).
pub const ROOT_ENV: &str = "HYSTERON_IPC_ROOT";

/// Where this process's groups live.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IpcLocation {
    /// The per-user directory: `/tmp/hysteron-<uid>` or `$HYSTERON_IPC_ROOT`.
    pub dir: PathBuf,
    /// iceoryx2's root path, `<dir>/iceoryx2/`: its node and service files.
    pub root: PathBuf,
    /// iceoryx2's file prefix, in `root` and in `/dev/shm`.
    pub prefix: String,
    /// The effective uid all of it belongs to.
    pub uid: u32,
    /// Set by [`ROOT_ENV`].
    pub overridden: bool,
}

/// The location for the calling user, from the effective uid and [`ROOT_ENV`]; creates
/// nothing.
pub fn location() -> IpcLocation {
    // SAFETY: geteuid has no preconditions and cannot fail.
    let uid = unsafe { libc::geteuid() };
    let env = std::env::var_os(ROOT_ENV).filter(|v| !v.is_empty());
    location_for(uid, env.as_deref().map(Path::new))
}

fn location_for(uid: u32, env: Option<&Path>) -> IpcLocation {
    match env {
        Some(dir) => IpcLocation {
            dir: dir.to_path_buf(),
            root: dir.join("iceoryx2"),
            // Names the directory too: two roots of one user share /dev/shm.
            prefix: format!(
                "iox2_{uid}_{:08x}_",
                fnv1a32(dir.as_os_str().as_encoded_bytes())
            ),
            uid,
            overridden: true,
        },
        None => {
            let dir = PathBuf::from(format!("/tmp/hysteron-{uid}"));
            IpcLocation {
                root: dir.join("iceoryx2"),
                dir,
                prefix: format!("iox2_{uid}_"),
                uid,
                overridden: false,
            }
        }
    }
}

/// 32-bit FNV-1a: a stable short tag for a path (not a security measure).
fn fnv1a32(bytes: &[u8]) -> u32 {
    bytes.iter().fold(0x811c_9dc5u32, |h, b| {
        (h ^ u32::from(*b)).wrapping_mul(0x0100_0193)
    })
}

/// Why the location cannot be used: the path it concerns and what to do, in one sentence.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RootProblem {
    /// The directory concerned.
    pub path: String,
    /// What is wrong and the fix.
    pub detail: String,
}

impl IpcLocation {
    /// Make `dir` and `root` exist as directories owned by [`IpcLocation::uid`]: created
    /// 0700; the default `dir`, if it exists with a wider mode, is narrowed to 0700. A path
    /// that is a symlink, not a directory, or owned by another uid is refused with the fix.
    pub fn prepare(&self) -> Result<(), RootProblem> {
        if !self.dir.is_absolute() {
            return Err(RootProblem {
                path: self.dir.display().to_string(),
                detail: format!("{ROOT_ENV} must be an absolute path"),
            });
        }
        let fix = if self.overridden {
            format!("set {ROOT_ENV} to a directory of yours, or unset it")
        } else {
            format!("set {ROOT_ENV} to a directory of yours")
        };
        if self.overridden {
            if let Some(parent) = self.dir.parent() {
                fs::create_dir_all(parent).map_err(|e| RootProblem {
                    path: parent.display().to_string(),
                    detail: format!("cannot create it: {e}; {fix}"),
                })?;
            }
        }
        for (dir, narrow) in [(&self.dir, !self.overridden), (&self.root, true)] {
            own_dir(dir, self.uid, narrow, &fix)?;
        }
        Ok(())
    }
}

/// `dir` exists, is a real directory owned by `uid`, and (with `narrow`) has mode 0700.
fn own_dir(dir: &Path, uid: u32, narrow: bool, fix: &str) -> Result<(), RootProblem> {
    let problem = |detail: String| RootProblem {
        path: dir.display().to_string(),
        detail,
    };
    match DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => return Ok(()),
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(problem(format!("cannot create it: {e}; {fix}"))),
    }
    // Not followed: in a world-writable /tmp a symlink could point anywhere.
    let meta = fs::symlink_metadata(dir).map_err(|e| problem(format!("cannot read it: {e}")))?;
    if !meta.file_type().is_dir() {
        return Err(problem(format!(
            "it exists and is not a directory (a symlink or a file); remove it or {fix}"
        )));
    }
    if meta.uid() != uid {
        return Err(problem(format!(
            "it is owned by uid {}, not by you (uid {uid}); remove it (as root: rm -rf {}) \
             or {fix}",
            meta.uid(),
            dir.display()
        )));
    }
    if narrow && meta.mode() & 0o077 != 0 {
        fs::set_permissions(dir, fs::Permissions::from_mode(0o700))
            .map_err(|e| problem(format!("cannot make it 0700: {e}; {fix}")))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_location_is_per_uid() {
        let l = location_for(1000, None);
        assert_eq!(l.dir, Path::new("/tmp/hysteron-1000"));
        assert_eq!(l.root, Path::new("/tmp/hysteron-1000/iceoryx2"));
        assert_eq!(l.prefix, "iox2_1000_");
        assert_ne!(location_for(0, None).prefix, l.prefix);
    }

    #[test]
    fn an_override_gets_its_own_prefix() {
        let a = location_for(1000, Some(Path::new("/srv/a")));
        let b = location_for(1000, Some(Path::new("/srv/b")));
        assert_eq!(a.root, Path::new("/srv/a/iceoryx2"));
        assert!(a.prefix.starts_with("iox2_1000_"));
        assert_ne!(a.prefix, b.prefix);
    }

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("hysteron-root-{tag}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn prepare_creates_both_directories_0700() {
        let d = scratch("create");
        let me = location().uid;
        let l = location_for(me, Some(&d));
        l.prepare().unwrap();
        for p in [&l.dir, &l.root] {
            assert_eq!(
                fs::metadata(p).unwrap().mode() & 0o777,
                0o700,
                "{}",
                p.display()
            );
        }
        l.prepare().unwrap();
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_directory_of_another_uid_is_refused_with_path_and_fix() {
        let d = scratch("owner");
        fs::create_dir_all(&d).unwrap();
        let me = location().uid;
        // Another user's directory, seen from a uid that does not own it.
        let l = location_for(me.wrapping_add(4242), Some(&d));
        let e = l.prepare().unwrap_err();
        assert_eq!(e.path, d.display().to_string());
        assert!(e.detail.contains(&format!("owned by uid {me}")), "{e:?}");
        assert!(e.detail.contains(ROOT_ENV), "{e:?}");
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_relative_override_is_refused() {
        let e = location_for(1, Some(Path::new("rel/dir")))
            .prepare()
            .unwrap_err();
        assert!(e.detail.contains("absolute"), "{e:?}");
    }
}
