//! `export`, `eval` and `report` killed with SIGKILL at any moment leave no half-written file
//! under a final name: every visible file in their output folder is byte-for-byte the file a
//! clean run writes (outputs go through a temporary file and a rename, `io::write_atomically`),
//! and a rerun completes the folder and removes the killed writer's temporary files. On the
//! small synthetic demo, from a filled store.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

mod common;

use common::SMALL_DEMO as SMALL;

/// The binary in `dir` with the store `store` (the outputs name their folder relative to the
/// working directory, so every run writes `out` in a folder of its own).
fn cycomatch(dir: &Path, store: &Path, args: &[&str]) -> Command {
    std::fs::create_dir_all(dir).unwrap();
    let mut c = Command::new(env!("CARGO_BIN_EXE_cycomatch"));
    c.current_dir(dir)
        .args(args)
        .args(SMALL)
        .env("CYCOMATCH_CACHE", store);
    c
}

/// Every file under `root` by relative path; `visible` keeps only names not starting with '.'
/// (the temporary files of an interrupted write are hidden).
fn files(root: &Path, visible: bool) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else if !visible || !p.file_name().unwrap().to_string_lossy().starts_with('.') {
                let rel = p.strip_prefix(root).unwrap().to_path_buf();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn killed_outputs_are_never_half_written() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let store = d.join("store");
    let status = cycomatch(&d.join("fill"), &store, &["run", "--quiet"])
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    // (command, its output argument, the folder it writes to)
    let commands: [(&str, &[&str], &str); 3] = [
        ("export", &["--out"], ""),
        ("eval", &["--out"], ""),
        ("report", &["-o"], "report.html"),
    ];
    let mut killed_midway = 0;
    for (cmd, flag, file) in commands {
        let target = if file.is_empty() {
            "out".to_string()
        } else {
            format!("out/{file}")
        };
        let args = [cmd, "--quiet", flag[0], target.as_str()];
        let reference_dir = d.join(format!("{cmd}-reference"));
        let ok = cycomatch(&reference_dir, &store, &args)
            .stdout(Stdio::null())
            .status()
            .unwrap();
        assert!(ok.success(), "{cmd} runs");
        let reference = files(&reference_dir.join("out"), false);
        assert!(!reference.is_empty(), "{cmd} wrote files");
        for (round, delay_ms) in [10u64, 40, 100, 250, 600].into_iter().enumerate() {
            let dir = d.join(format!("{cmd}-killed-{round}"));
            let mut child = cycomatch(&dir, &store, &args)
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap();
            std::thread::sleep(std::time::Duration::from_millis(delay_ms));
            if child.try_wait().unwrap().is_none() {
                child.kill().unwrap(); // SIGKILL
                killed_midway += 1;
            }
            let _ = child.wait();
            let out = dir.join("out");
            for (rel, bytes) in files(&out, true) {
                assert!(
                    reference.get(&rel) == Some(&bytes),
                    "{cmd} killed after {delay_ms} ms left {} different from a clean run's",
                    rel.display()
                );
            }
            // A rerun completes the folder.
            let ok = cycomatch(&dir, &store, &args)
                .stdout(Stdio::null())
                .status()
                .unwrap();
            assert!(ok.success(), "{cmd} reruns");
            let rerun = files(&out, true);
            if Path::new("/proc/self").exists() {
                let left: Vec<_> = files(&out, false)
                    .into_keys()
                    .filter(|p| !rerun.contains_key(p))
                    .collect();
                assert!(
                    left.is_empty(),
                    "{cmd}: temporary files left after the rerun: {left:?}"
                );
            }
            let names = |m: &BTreeMap<PathBuf, Vec<u8>>| m.keys().cloned().collect::<Vec<_>>();
            assert_eq!(names(&rerun), names(&reference), "{cmd}: the rerun's files");
            for (rel, bytes) in &rerun {
                assert!(
                    reference.get(rel) == Some(bytes),
                    "{cmd}: the rerun wrote {} unlike a clean run",
                    rel.display()
                );
            }
        }
    }
    eprintln!("{killed_midway} of 15 kills landed while a command was running");
    assert!(
        killed_midway > 0,
        "at least one kill must land while a command is writing"
    );
}
