//! A full disk is an error, never a crash: import, decompose and bands on a
//! small tmpfs that fills up exit 1 naming the file (no SIGBUS from a
//! mapped write into a hole), and the same command rerun once there is
//! space completes with the bytes of a run that never lacked it.
//!
//! Mounting needs root (CI runs as root); elsewhere the test says so and
//! does nothing.

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::util::*;

/// A tmpfs mounted for the test, unmounted when dropped (also on panic).
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: &Path, kib: u64) -> Tmpfs {
        std::fs::create_dir_all(at).unwrap();
        let st = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={kib}k"), "tmpfs", p(at)])
            .status()
            .expect("mount runs");
        assert!(st.success(), "mount a {kib} KiB tmpfs at {}", at.display());
        Tmpfs(at.to_path_buf())
    }

    /// Makes the file system `free` KiB larger than what it holds now.
    fn leave_free(&self, free: u64) {
        let out = Command::new("df")
            .args(["-k", "--output=used", p(&self.0)])
            .output()
            .unwrap();
        let used: u64 = String::from_utf8_lossy(&out.stdout)
            .lines()
            .nth(1)
            .unwrap()
            .trim()
            .parse()
            .unwrap();
        let st = Command::new("mount")
            .args(["-o", &format!("remount,size={}k", used + free), p(&self.0)])
            .status()
            .unwrap();
        assert!(st.success(), "remount {}", self.0.display());
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status").is_ok_and(|s| {
        s.lines()
            .find(|l| l.starts_with("Uid:"))
            .is_some_and(|l| l.split_whitespace().nth(2) == Some("0"))
    })
}

/// Runs `args`, which must fail for lack of space: exit 1 (not a signal),
/// a message naming a file under `under`.
fn fails_for_space(args: &[&str], under: &Path) {
    let (code, _, err) = run(args);
    assert_eq!(code, 1, "{args:?} on a full disk: exit {code}: {err}");
    assert!(
        err.contains(p(under)) && err.to_lowercase().contains("space"),
        "{args:?}: the message names the file and the lack of space: {err}"
    );
}

fn bodies(dir: &Path) -> Vec<(String, Vec<u8>)> {
    files_of(dir)
        .into_iter()
        .filter(|(name, _)| name.ends_with(".ply"))
        .map(|(name, bytes)| {
            let body = ply_body(&name, &bytes).to_vec();
            (name, body)
        })
        .collect()
}

#[test]
fn a_full_disk_is_an_error_and_a_rerun_with_space_completes() {
    if !is_root() {
        eprintln!("a_full_disk_is_an_error: needs root to mount a tmpfs; not run");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let mesh = synth_mesh(meshbands::synth::Surface::Saddle, |c| c.grid = 200).mesh;
    let ply = dir.path().join("m.ply");
    write_mesh(&ply, &mesh);
    // The run that never lacks space.
    let clean = dir.path().join("clean");
    for args in [
        vec!["-q", "import", p(&ply), "-o", p(&clean)],
        vec!["-q", "decompose", p(&clean), "--levels", "6"],
        vec![
            "-q",
            "bands",
            p(&clean),
            "-o",
            p(&dir.path().join("clean-bands")),
        ],
    ] {
        let (code, _, err) = run(&args);
        assert_eq!(code, 0, "{args:?}: {err}");
    }

    let disk = Tmpfs::mount(&dir.path().join("disk"), 64);
    let store = disk.0.join("s");
    let out = disk.0.join("bands");
    fails_for_space(&["-q", "import", p(&ply), "-o", p(&store)], &disk.0);
    assert!(!store.exists(), "a failed import leaves no store");
    disk.leave_free(64 << 10);
    let (code, _, err) = run(&["-q", "import", p(&ply), "-o", p(&store)]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(store_arrays(&store), store_arrays(&clean), "the same store");

    disk.leave_free(256);
    fails_for_space(&["-q", "decompose", p(&store), "--levels", "6"], &store);
    disk.leave_free(64 << 10);
    let (code, _, err) = run(&["-q", "decompose", p(&store), "--levels", "6"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(level_files(&store), level_files(&clean), "the same levels");

    disk.leave_free(256);
    fails_for_space(&["-q", "bands", p(&store), "-o", p(&out)], &disk.0);
    disk.leave_free(64 << 10);
    let (code, _, err) = run(&["-q", "bands", p(&store), "-o", p(&out)]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(bodies(&out), bodies(&dir.path().join("clean-bands")));
}
