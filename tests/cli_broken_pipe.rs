//! A reader that stops early (`cycomatch status --json | head`) ends the command quietly: the
//! closed pipe ends it as it ends other Unix tools (SIGPIPE), never with a panic message.

use std::os::unix::process::ExitStatusExt;
use std::process::{Command, Stdio};

#[test]
fn a_closed_stdout_ends_status_without_a_panic() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(
        tmp.path().join("p.toml"),
        "[collection]\nsynthetic = { shapes = 4, subdivisions = 2 }\n",
    )
    .unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .current_dir(tmp.path())
        .args(["status", "p.toml", "--json", "--all"])
        .env_remove("CYCOMATCH_CACHE")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The reader is gone before the command has written anything (it reads the meshes first),
    // so its first write meets a closed pipe.
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        out.status.success() || out.status.signal() == Some(libc::SIGPIPE),
        "{:?}: {stderr}",
        out.status
    );
}
