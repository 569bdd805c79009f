//! `cycomatch slurm` on a real single-node Slurm: the test starts munge (unless it runs),
//! slurmctld and slurmd on localhost with a configuration of its own, submits an 8-shape synthetic
//! collection as 3 shards per phase, pre-empts one shard mid-way (`scontrol requeue`: the task is
//! killed and queued again), and checks that every stage instance was computed exactly once across
//! the shards (the per-shard `--log-computed` records), that the exported maps are byte-identical
//! to a one-machine run's and that `cycomatch eval` agrees.
//!
//! Needs root and Debian's `slurm-wlm` and `munge` (`.ci/run` installs them); without them it says
//! so and passes, unless `CYCOMATCH_REQUIRE_SLURM=1` (set by `.ci/run` once they are installed).

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;

/// The built-in collection with 8 shapes, at the small demo's settings.
fn collection() -> Vec<&'static str> {
    let mut args = vec!["--set", "collection.synthetic.shapes=8"];
    args.extend_from_slice(common::SMALL_DEMO);
    args
}

fn found(program: &str) -> bool {
    Command::new("sh")
        .arg("-c")
        .arg(format!("command -v {program}"))
        .stdout(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn sh(script: &str, conf: &Path) -> (bool, String) {
    let out = Command::new("sh")
        .arg("-c")
        .arg(script)
        .env("SLURM_CONF", conf)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}

/// The daemons this test started, stopped when it ends (also on a failed assertion).
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
    started_munge: bool,
}

impl Cluster {
    fn start(dir: &Path) -> Cluster {
        let host = String::from_utf8(Command::new("hostname").arg("-s").output().unwrap().stdout)
            .unwrap()
            .trim()
            .to_string();
        let d = dir.display();
        let conf = dir.join("slurm.conf");
        // Ports of its own, so a Slurm already running here is not disturbed.
        let port = 17000 + (std::process::id() % 1000) * 2;
        std::fs::create_dir_all(dir.join("state")).unwrap();
        std::fs::create_dir_all(dir.join("spool")).unwrap();
        std::fs::write(
            &conf,
            format!(
                "ClusterName=cycomatchtest\nSlurmctldHost={host}\nSlurmUser=root\nSlurmdUser=root\n\
                 AuthType=auth/munge\nProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\n\
                 SelectType=select/cons_tres\nSelectTypeParameters=CR_Core\nSchedulerType=sched/backfill\n\
                 StateSaveLocation={d}/state\nSlurmdSpoolDir={d}/spool\n\
                 SlurmctldPidFile={d}/slurmctld.pid\nSlurmdPidFile={d}/slurmd.pid\n\
                 SlurmctldLogFile={d}/slurmctld.log\nSlurmdLogFile={d}/slurmd.log\n\
                 SlurmctldPort={port}\nSlurmdPort={}\nReturnToService=2\nMpiDefault=none\n\
                 JobCompType=jobcomp/none\nAccountingStorageType=accounting_storage/none\n\
                 NodeName={host} CPUs=2 RealMemory=2000 State=UNKNOWN\n\
                 PartitionName=test Nodes={host} Default=YES MaxTime=INFINITE State=UP\n",
                port + 1
            ),
        )
        .unwrap();
        let started_munge = if sh("munge -n | unmunge >/dev/null 2>&1", &conf).0 {
            false
        } else {
            let (ok, text) = sh(
                "mkdir -p /etc/munge /run/munge /var/lib/munge /var/log/munge && \
                 { [ -s /etc/munge/munge.key ] || dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 2>/dev/null; } && \
                 chown -R munge:munge /etc/munge /run/munge /var/lib/munge /var/log/munge && \
                 chmod 400 /etc/munge/munge.key && munged --force",
                &conf,
            );
            assert!(ok, "starting munged: {text}");
            true
        };
        let cluster = Cluster {
            dir: dir.to_path_buf(),
            conf: conf.clone(),
            started_munge,
        };
        let (ok, text) = sh("slurmctld && slurmd", &conf);
        assert!(ok, "starting slurmctld and slurmd: {text}");
        let started = Instant::now();
        while !sh("sinfo -h -o %t | grep -q idle", &conf).0 {
            assert!(
                started.elapsed() < Duration::from_secs(60),
                "the node never became idle: {}",
                sh("sinfo; tail -5 slurmctld.log", &conf).1
            );
            std::thread::sleep(Duration::from_millis(300));
        }
        cluster
    }

    fn sh(&self, script: &str) -> (bool, String) {
        sh(script, &self.conf)
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = self.sh("scancel --user=root --partition=test");
        let mut pid_files: Vec<PathBuf> = ["slurmd", "slurmctld"]
            .iter()
            .map(|d| self.dir.join(format!("{d}.pid")))
            .collect();
        if self.started_munge {
            pid_files.push(PathBuf::from("/run/munge/munged.pid"));
        }
        for pid in pid_files {
            // Stop it and wait (up to 10 s) until it is gone, so nothing outlives the test.
            let _ = self.sh(&format!(
                "[ -f {0} ] && p=$(cat {0}) && kill $p && \
                 for i in $(seq 100); do kill -0 $p 2>/dev/null || break; sleep 0.1; done",
                pid.display()
            ));
        }
    }
}

fn cycomatch(dir: &Path, store: &Path, args: &[&str]) -> Value {
    std::fs::create_dir_all(dir).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_cycomatch"))
        .current_dir(dir)
        .args(args)
        .args(collection())
        .arg("--json")
        .env("CYCOMATCH_CACHE", store)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_pipeline_runs_as_slurm_job_arrays_and_survives_a_preempted_shard() {
    let required = std::env::var("CYCOMATCH_REQUIRE_SLURM").is_ok_and(|v| v == "1");
    let missing: Vec<&str> = ["sbatch", "slurmctld", "slurmd", "munged", "scontrol"]
        .into_iter()
        .filter(|p| !found(p))
        .collect();
    let root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    if !missing.is_empty() || !root {
        let why = if root {
            format!(
                "{} not installed (apt-get install slurm-wlm munge)",
                missing.join(", ")
            )
        } else {
            "not root (the test starts slurmctld and slurmd as root)".to_string()
        };
        assert!(!required, "CYCOMATCH_REQUIRE_SLURM=1 but {why}");
        eprintln!("skipped: {why}");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let cluster = Cluster::start(&d.join("slurm"));

    // The one-machine run to compare with.
    let local = d.join("local");
    cycomatch(&local, &d.join("local-store"), &["run"]);
    let local_eval = cycomatch(&local, &d.join("local-store"), &["eval", "-q"]);

    let work = d.join("cluster");
    let store = d.join("cluster-store");
    std::fs::create_dir_all(&work).unwrap();
    let submitted = {
        let out = Command::new(env!("CARGO_BIN_EXE_cycomatch"))
            .current_dir(&work)
            .args(["slurm", "--workers", "3", "--cpus-per-task", "1", "--json"])
            .args(collection())
            .env("CYCOMATCH_CACHE", &store)
            .env("SLURM_CONF", &cluster.conf)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice::<Value>(&out.stdout).unwrap()
    };
    let jobs: Vec<String> = submitted["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j[1].as_str().unwrap().to_string())
        .collect();
    assert_eq!(jobs.len(), 4, "three phases and the final job");
    let logs = PathBuf::from(submitted["logs"].as_str().unwrap());

    // Pre-empt shard 1 of the edges phase once it has stored some of its work.
    let victim = format!("{}_1", jobs[1]);
    let record = logs.join("computed-edges-1.tsv");
    let started = Instant::now();
    while std::fs::read_to_string(&record).map_or(0, |t| t.lines().count()) < 2 {
        assert!(
            started.elapsed() < Duration::from_secs(240),
            "shard 1 of the edges phase never started: {}",
            cluster.sh("squeue").1
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let (ok, text) = cluster.sh(&format!("scontrol requeue {victim}"));
    assert!(ok, "requeue: {text}");
    // A requeued job waits a while before it may start again; let it start now.
    let started = Instant::now();
    loop {
        let state = cluster
            .sh(&format!("squeue -h -j {victim} -o %T"))
            .1
            .trim()
            .to_string();
        if state == "PENDING"
            && cluster
                .sh(&format!("scontrol update jobid={victim} StartTime=now"))
                .0
        {
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the requeued task did not become pending: {state}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let started = Instant::now();
    let ids = jobs.join(",");
    while !cluster
        .sh(&format!("squeue -h -j {ids}"))
        .1
        .trim()
        .is_empty()
    {
        assert!(
            started.elapsed() < Duration::from_secs(600),
            "the jobs did not finish: {}",
            cluster.sh("squeue").1
        );
        std::thread::sleep(Duration::from_millis(500));
    }
    let final_run: Value = serde_json::from_str(
        &std::fs::read_to_string(logs.join("final-run.json")).unwrap_or_else(|e| {
            panic!(
                "the final job wrote no summary ({e}): {}",
                std::fs::read_to_string(logs.join("cycomatch-final.out")).unwrap_or_default()
            )
        }),
    )
    .unwrap();
    // The shards computed every stage; the final run evaluates (a shard does not).
    assert_eq!(
        common::total_computed(&final_run),
        common::computed(&final_run, "evaluation"),
        "the shards computed everything: {}",
        final_run["stages"]
    );

    // Who computed what: every instance once over all shards and attempts.
    let mut counts: std::collections::BTreeMap<String, usize> = Default::default();
    for e in std::fs::read_dir(&logs).unwrap() {
        let p = e.unwrap().path();
        if p.file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("computed-")
        {
            for line in std::fs::read_to_string(&p).unwrap().lines() {
                *counts
                    .entry(line.split('\t').next().unwrap().to_string())
                    .or_default() += 1;
            }
        }
    }
    let instances: u64 = final_run["stages"]
        .as_object()
        .unwrap()
        .iter()
        .filter(|(stage, _)| *stage != "evaluation")
        .map(|(_, c)| c["cached"].as_u64().unwrap())
        .sum();
    // Each instance recorded once, except that the pre-empted attempt may have been killed
    // between storing an entry and recording it (one line fewer); none twice, since the
    // requeued attempt finds that entry stored.
    let missing = instances.saturating_sub(counts.len() as u64);
    assert!(
        counts.len() as u64 <= instances && missing <= 1,
        "{} recorded for {instances} instances: {counts:?}",
        counts.len()
    );
    assert!(counts.values().all(|&n| n == 1), "{counts:?}");
    let requeued = cluster.sh(&format!("scontrol show job {victim}")).1;
    assert!(requeued.contains("Restarts=1"), "{requeued}");

    // The results are the one-machine run's, bit for bit.
    let maps = |dir: &Path| common::read_maps(&dir.join("demo-out").join("maps"));
    assert_eq!(maps(&work), maps(&local));
    let cluster_eval = cycomatch(&work, &store, &["eval", "-q"]);
    assert!(local_eval["methods"].is_object());
    assert_eq!(cluster_eval["methods"], local_eval["methods"]);
    assert!(work.join("demo-out").join("report.html").exists());
    drop(cluster);
}
