//! `cycomatch slurm [PIPELINE] --workers N`: the pipeline as Slurm jobs on a cluster whose nodes
//! share a file system — one job array per phase, each task a shard (`run --shard I/N --phase P`),
//! chained with `--dependency=afterok`, then one job that evaluates, exports and writes the report.
//!
//! Slurm does the scheduling; the store makes every stage instance idempotent, so a failed or
//! pre-empted task is simply run again (`--requeue`), and claims (engine/sharing.rs) keep two
//! attempts of one task from computing the same entry twice. Every path in the scripts is
//! absolute (binary, pipeline, store, working folder), so the jobs run the same from any node.

use crate::pipeline::Pipeline;
use crate::scheduler::Phase;
use anyhow::Context;
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
#[command(
    long_about = "Write the pipeline as Slurm batch scripts and submit them: one job array per \
phase (shapes, edges, collection), N tasks each, every task `cycomatch run --shard I/N --phase P` \
against the one shared store, chained with --dependency=afterok; then a job that runs the pipeline \
once more (every stage a hit: evaluation, export, gc roots) and writes the HTML report. Tasks are \
requeued when they fail or are pre-empted; the store makes that safe.\n\n\
Examples:\n  cycomatch slurm pipelines/faust_r_subject.toml --workers 8 --partition cpu --time 01:00:00\n  \
cycomatch slurm pipelines/faust_r_subject.toml --workers 4 --dry-run"
)]
pub struct Args {
    /// Pipeline file (TOML). Default: the built-in demo.
    pub pipeline: Option<PathBuf>,
    /// Override a key of the pipeline: --set refine.alpha=0.4 (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Tasks per phase (array size): the number of shards.
    #[arg(long)]
    pub workers: usize,
    /// Slurm partition (`sbatch --partition`).
    #[arg(long)]
    pub partition: Option<String>,
    /// Time limit of each task (`sbatch --time`, e.g. 01:00:00).
    #[arg(long)]
    pub time: Option<String>,
    /// CPUs per task (`sbatch --cpus-per-task`); each shard uses that many workers.
    #[arg(long, default_value_t = 2)]
    pub cpus_per_task: usize,
    /// Memory per task (`sbatch --mem`, e.g. 8G).
    #[arg(long)]
    pub mem: Option<String>,
    /// Folder for the scripts, the task logs and the per-shard records of what each computed
    /// (default: `slurm` in the pipeline's export folder).
    #[arg(long)]
    pub scripts: Option<PathBuf>,
    /// Write the scripts and print them and the sbatch commands, without submitting.
    #[arg(long)]
    pub dry_run: bool,
    /// Print one JSON document (scripts, job ids).
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Submission {
    scripts: Vec<String>,
    /// Job ids by script, in submission order (empty with --dry-run).
    jobs: Vec<(String, String)>,
    store: String,
    logs: String,
}

/// `s` quoted for a POSIX shell.
fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-=,:+@%".contains(c))
    {
        return s.to_string();
    }
    format!("'{}'", s.replace('\'', r"'\''"))
}

/// `p` made absolute against the working folder, with its `.` components dropped.
fn absolute(p: &Path) -> anyhow::Result<PathBuf> {
    let full = if p.is_absolute() {
        p.to_path_buf()
    } else {
        std::env::current_dir()?.join(p)
    };
    Ok(full.components().collect())
}

/// The `cycomatch` arguments naming the pipeline and its overrides, quoted.
fn pipeline_args(pipeline: Option<&Path>, set: &[String]) -> anyhow::Result<String> {
    let mut args = Vec::new();
    if let Some(p) = pipeline {
        args.push(shell_quote(&absolute(p)?.display().to_string()));
    }
    for s in set {
        args.push("--set".to_string());
        args.push(shell_quote(s));
    }
    Ok(args.join(" "))
}

struct ScriptPaths {
    binary: String,
    workdir: String,
    store: String,
    logs: PathBuf,
    pipeline_args: String,
}

fn header(a: &Args, name: &str, logs: &Path, array: bool) -> String {
    let mut h = String::from("#!/bin/bash\n");
    h.push_str(&format!("#SBATCH --job-name={name}\n"));
    if array {
        h.push_str(&format!("#SBATCH --array=0-{}\n", a.workers - 1));
        h.push_str(&format!(
            "#SBATCH --output={}/{name}-%a.out\n",
            logs.display()
        ));
    } else {
        h.push_str(&format!("#SBATCH --output={}/{name}.out\n", logs.display()));
    }
    h.push_str("#SBATCH --open-mode=append\n#SBATCH --requeue\n");
    h.push_str(&format!("#SBATCH --cpus-per-task={}\n", a.cpus_per_task));
    for (flag, value) in [
        ("partition", &a.partition),
        ("time", &a.time),
        ("mem", &a.mem),
    ] {
        if let Some(v) = value {
            h.push_str(&format!("#SBATCH --{flag}={v}\n"));
        }
    }
    h
}

fn body(c: &ScriptPaths) -> String {
    format!(
        "set -euo pipefail\ncd {}\nexport CYCOMATCH_CACHE={}\n",
        shell_quote(&c.workdir),
        shell_quote(&c.store)
    )
}

fn phase_script(a: &Args, c: &ScriptPaths, phase: Phase) -> String {
    let name = format!("cycomatch-{}", phase.name());
    let logs = shell_quote(&c.logs.display().to_string());
    format!(
        "{}{}# Shard $SLURM_ARRAY_TASK_ID of {n}; a requeued attempt appends to the same records.\n\
         exec {} run {} --shard \"$SLURM_ARRAY_TASK_ID/{n}\" --phase {p} --set run.workers={cpus} --quiet --json \\\n  \
         --log-computed {logs}/computed-{p}-\"$SLURM_ARRAY_TASK_ID\".tsv > {logs}/{p}-\"$SLURM_ARRAY_TASK_ID\".json\n",
        header(a, &name, &c.logs, true),
        body(c),
        shell_quote(&c.binary),
        c.pipeline_args,
        n = a.workers,
        p = phase.name(),
        cpus = a.cpus_per_task,
    )
}

fn final_script(a: &Args, c: &ScriptPaths) -> String {
    let logs = shell_quote(&c.logs.display().to_string());
    format!(
        "{}{}# Every stage is stored by now: this evaluates, exports, records the run and writes the report.\n\
         {b} run {args} --quiet --json > {logs}/final-run.json\n\
         {b} report {args} --quiet\n",
        header(a, "cycomatch-final", &c.logs, false),
        body(c),
        b = shell_quote(&c.binary),
        args = c.pipeline_args,
    )
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(a.workers >= 1, "--workers must be at least 1");
    anyhow::ensure!(a.cpus_per_task >= 1, "--cpus-per-task must be at least 1");
    // Loading checks the pipeline and its overrides now, not on the cluster.
    let pipeline = Pipeline::load(a.pipeline.as_deref(), &a.set)?;
    let scripts = absolute(
        &a.scripts
            .clone()
            .unwrap_or_else(|| pipeline.export_dir().join("slurm")),
    )?;
    let logs = scripts.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let c = ScriptPaths {
        binary: std::env::current_exe()?.display().to_string(),
        workdir: std::env::current_dir()?.display().to_string(),
        store: absolute(&pipeline.store_dir())?.display().to_string(),
        logs: logs.clone(),
        pipeline_args: pipeline_args(a.pipeline.as_deref(), &a.set)?,
    };
    let mut written = Vec::new();
    for phase in Phase::ALL {
        written.push((
            scripts.join(format!("{}.sbatch", phase.name())),
            phase_script(&a, &c, phase),
        ));
    }
    written.push((scripts.join("final.sbatch"), final_script(&a, &c)));
    for (path, text) in &written {
        crate::io::write_atomically(path, text.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let mut jobs: Vec<(String, String)> = Vec::new();
    for (k, (path, text)) in written.iter().enumerate() {
        if a.dry_run {
            if !a.json {
                let dep = if k == 0 {
                    ""
                } else {
                    " --dependency=afterok:<the previous job>"
                };
                println!(
                    "# {}
{text}",
                    path.display()
                );
                println!("# submit: sbatch --parsable{dep} {}\n", path.display());
            }
            continue;
        }
        let mut cmd = std::process::Command::new("sbatch");
        cmd.arg("--parsable");
        if let Some((_, previous)) = jobs.last() {
            cmd.arg(format!("--dependency=afterok:{previous}"));
        }
        cmd.arg(path);
        let out = cmd
            .output()
            .with_context(|| format!("running sbatch {} (is Slurm installed?)", path.display()))?;
        anyhow::ensure!(
            out.status.success(),
            "sbatch {} failed: {}",
            path.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        );
        // --parsable prints `jobid[;cluster]`.
        let id = String::from_utf8_lossy(&out.stdout)
            .trim()
            .split(';')
            .next()
            .unwrap_or("")
            .to_string();
        anyhow::ensure!(
            !id.is_empty(),
            "sbatch {} printed no job id",
            path.display()
        );
        jobs.push((path.display().to_string(), id));
    }
    let submission = Submission {
        scripts: written
            .iter()
            .map(|(p, _)| p.display().to_string())
            .collect(),
        jobs,
        store: c.store.clone(),
        logs: logs.display().to_string(),
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&submission)?);
    } else if !a.dry_run {
        for (script, id) in &submission.jobs {
            println!("submitted job {id}: {script}");
        }
        println!(
            "logs and per-shard records in {}; `squeue` shows the jobs",
            submission.logs
        );
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quoting_survives_the_shell() {
        for s in [
            "plain",
            "collection.glob='tr_reg_0?'",
            "with space",
            "it's",
            "",
            "a\"b$c`d",
        ] {
            let out = std::process::Command::new("sh")
                .arg("-c")
                .arg(format!("printf %s {}", shell_quote(s)))
                .output()
                .unwrap();
            assert_eq!(String::from_utf8(out.stdout).unwrap(), s);
        }
    }
}
