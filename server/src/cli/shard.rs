//! Sharded sweeps: `swarmstep sweep --shard K/N` runs one part of a sweep and writes it as JSON
//! lines; `swarmstep sweep merge` checks that a set of parts is one whole sweep and renders it
//! through the same `sweep::report` and `sweep_out::emit` as an unsharded sweep, so the merged output
//! is the unsharded output by construction (apart from `timing`).
//!
//! A part is three kinds of line: first a header `{"part": {"shard": [K, N], "runs": M,
//! "of": TOTAL}, "sweep": IDENTITY, "cells": [CELL…]}`, then one line per run `{"run": I,
//! "cell": C, "seed": S, "wall_seconds": T, "summary": RUN}` in increasing I, and last
//! `{"done": {"runs": M, "threads": P, "wall_seconds": W}}`. Run I of the sweep (cells × seeds
//! in the unsharded order, from 0) belongs to part (I mod N) + 1.

use super::sweep::{
    self, CellPlan, FORMAT, PartTiming, RunTiming, SweepIdentity, SweepRun, Timing,
};
use super::sweep_args::{MergeArgs, SweepArgs};
use super::sweep_out;
use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;
use swarmstep_proto::RunSummary;

/// Which part: `k` of `n`, `k` from 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub k: usize,
    pub n: usize,
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.k, self.n)
    }
}

impl Shard {
    /// Parse `K/N` with 1 <= K <= N.
    pub fn parse(text: &str) -> anyhow::Result<Shard> {
        let bad = || format!("--shard: {text:?} is not K/N (e.g. 2/3: the second of 3 parts)");
        let (k, n) = text.split_once('/').with_context(bad)?;
        let k: usize = k.trim().parse().with_context(bad)?;
        let n: usize = n.trim().parse().with_context(bad)?;
        if n == 0 {
            bail!("--shard: {text:?}: N must be at least 1 part");
        }
        if k == 0 {
            bail!("--shard: {text:?}: K counts from 1 (the parts of {n} are 1/{n} to {n}/{n})");
        }
        if k > n {
            bail!("--shard: {text:?}: K is larger than N (the parts of {n} are 1/{n} to {n}/{n})");
        }
        Ok(Shard { k, n })
    }

    /// The indices of the runs of this part among `total` runs.
    pub fn runs(&self, total: usize) -> Vec<usize> {
        (self.k - 1..total).step_by(self.n).collect()
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct PartInfo {
    /// `[K, N]`.
    shard: [usize; 2],
    /// Runs in this part.
    runs: usize,
    /// Runs in the whole sweep.
    of: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Header {
    part: PartInfo,
    sweep: SweepIdentity,
    cells: Vec<CellPlan>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct RunLine {
    run: usize,
    cell: usize,
    seed: u64,
    wall_seconds: f64,
    summary: RunSummary,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct DoneInfo {
    runs: usize,
    threads: usize,
    wall_seconds: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct DoneLine {
    done: DoneInfo,
}

/// `swarmstep sweep --shard K/N`: run this part's runs and write the part.
pub fn shard_command(args: &SweepArgs, shard: &str) -> anyhow::Result<()> {
    let shard = Shard::parse(shard)?;
    let plan = sweep::plan(args)?;
    let total = plan.cells.len() * plan.id.seeds.len();
    let mine = shard.runs(total);
    let started = Instant::now();
    let done = sweep::run_jobs(&plan, &mine)?;
    let wall_seconds = started.elapsed().as_secs_f64();
    let mut text = serde_json::to_string(&Header {
        part: PartInfo {
            shard: [shard.k, shard.n],
            runs: mine.len(),
            of: total,
        },
        sweep: plan.id.clone(),
        cells: plan.cells.clone(),
    })?;
    text.push('\n');
    for (i, run, timing) in done {
        text.push_str(&serde_json::to_string(&RunLine {
            run: i,
            cell: run.cell,
            seed: timing.seed,
            wall_seconds: timing.wall_seconds,
            summary: run.summary,
        })?);
        text.push('\n');
    }
    text.push_str(&serde_json::to_string(&DoneLine {
        done: DoneInfo {
            runs: mine.len(),
            threads: rayon::current_num_threads(),
            wall_seconds,
        },
    })?);
    text.push('\n');
    match &args.out {
        Some(path) => std::fs::write(path, text)
            .with_context(|| format!("--out: writing part {shard} to {}", path.display()))?,
        None => {
            let mut stdout = std::io::stdout().lock();
            stdout.write_all(text.as_bytes())?;
            stdout.flush()?;
        }
    }
    Ok(())
}

/// One part as read from its file.
struct Part {
    file: String,
    header: Header,
    /// The header as written, to compare parts field by field.
    raw_sweep: Value,
    raw_cells: Value,
    runs: Vec<RunLine>,
    done: DoneInfo,
}

fn read_part(path: &Path) -> anyhow::Result<Part> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).with_context(|| format!("reading part {file}"))?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let not_a_part = || {
        anyhow::anyhow!(
            "{file} is not a sweep part: its first line is not the header that `swarmstep sweep --shard K/N` writes"
        )
    };
    let (_, first) = lines.next().ok_or_else(not_a_part)?;
    let head: Value = serde_json::from_str(first).map_err(|_| not_a_part())?;
    if head.get("part").is_none() {
        return Err(not_a_part());
    }
    let format = head.pointer("/sweep/format").and_then(Value::as_u64);
    if format != Some(u64::from(FORMAT)) {
        bail!(
            "{file}: sweep format {} (this swarmstep reads format {FORMAT}; merge with the version that made the parts)",
            format.map_or("missing".to_string(), |f| f.to_string())
        );
    }
    let header: Header = serde_json::from_value(head.clone())
        .with_context(|| format!("{file}: line 1 (the header)"))?;
    let mut runs = Vec::new();
    let mut done = None;
    for (n, line) in lines {
        let at = n + 1;
        if done.is_some() {
            bail!("{file}: line {at} follows the part's closing `done` line");
        }
        let v: Value =
            serde_json::from_str(line).with_context(|| format!("{file}: line {at} is not JSON"))?;
        if v.get("done").is_some() {
            let d: DoneLine =
                serde_json::from_value(v).with_context(|| format!("{file}: line {at}"))?;
            done = Some(d.done);
        } else {
            let r: RunLine = serde_json::from_value(v)
                .with_context(|| format!("{file}: line {at} is not a run of the sweep"))?;
            runs.push(r);
        }
    }
    let [k, n] = header.part.shard;
    let done = done.with_context(|| {
        format!(
            "{file} (part {k}/{n}) is unfinished: it has no closing `done` line (did its `swarmstep sweep --shard {k}/{n}` fail or get cut short?)"
        )
    })?;
    Ok(Part {
        file,
        raw_sweep: head["sweep"].clone(),
        raw_cells: head["cells"].clone(),
        header,
        runs,
        done,
    })
}

/// What differs between two identities, by field name.
fn differing_fields(a: &Value, b: &Value) -> Vec<String> {
    match (a.as_object(), b.as_object()) {
        (Some(a), Some(b)) => {
            let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter()
                .filter(|k| a.get(*k) != b.get(*k))
                .cloned()
                .collect()
        }
        _ => vec!["sweep".to_string()],
    }
}

/// Check that `parts` are every part of one sweep exactly once, and put its runs back in the
/// sweep's order.
fn combine(parts: Vec<Part>) -> anyhow::Result<sweep::SweepReport> {
    let first = parts.first().context("sweep merge: no parts given")?;
    let n = first.header.part.shard[1];
    for p in &parts {
        if p.raw_sweep != first.raw_sweep {
            bail!(
                "{} is a part of a different sweep than {}: its {} differ (merge only the parts of one `swarmstep sweep --shard K/N` command line)",
                p.file,
                first.file,
                differing_fields(&p.raw_sweep, &first.raw_sweep).join(", ")
            );
        }
        if p.raw_cells != first.raw_cells {
            bail!(
                "{} is a part of a different sweep than {}: its cells differ",
                p.file,
                first.file
            );
        }
        let [pk, pn] = p.header.part.shard;
        if pn != n {
            bail!(
                "{} is part {pk}/{pn} but {} is a part of {n}: parts of one sweep share their N",
                p.file,
                first.file
            );
        }
        if pk == 0 || pk > pn {
            bail!(
                "{}: part {pk}/{pn} is not a part (want 1 <= K <= N)",
                p.file
            );
        }
    }
    let mut by_k: BTreeMap<usize, &Part> = BTreeMap::new();
    for p in &parts {
        let k = p.header.part.shard[0];
        if let Some(other) = by_k.insert(k, p) {
            bail!(
                "part {k}/{n} is given twice: {} and {} (give each part once)",
                other.file,
                p.file
            );
        }
    }
    let missing: Vec<String> = (1..=n)
        .filter(|k| !by_k.contains_key(k))
        .map(|k| format!("{k}/{n}"))
        .collect();
    if !missing.is_empty() {
        bail!(
            "part{} {} of the sweep {} missing (given: {})",
            if missing.len() > 1 { "s" } else { "" },
            missing.join(", "),
            if missing.len() > 1 { "are" } else { "is" },
            by_k.values()
                .map(|p| format!("{}/{n} in {}", p.header.part.shard[0], p.file))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let id = first.header.sweep.clone();
    let cells = first.header.cells.clone();
    let jobs = sweep::jobs(&id, cells.len());
    let total = jobs.len();
    let mut slots: Vec<Option<(SweepRun, RunTiming)>> = vec![None; total];
    let mut part_timing = Vec::new();
    for (k, p) in &by_k {
        let shard = Shard { k: *k, n };
        if p.header.part.of != total {
            bail!(
                "{}: its header counts {} runs in the sweep, but its grid and seeds make {total}",
                p.file,
                p.header.part.of
            );
        }
        let want = shard.runs(total);
        let got: Vec<usize> = p.runs.iter().map(|r| r.run).collect();
        if got != want || p.done.runs != want.len() || p.header.part.runs != want.len() {
            bail!(
                "{} (part {shard}) does not hold exactly its runs: want {} runs ({}), it has {} ({})",
                p.file,
                want.len(),
                brief(&want),
                got.len(),
                brief(&got)
            );
        }
        for r in &p.runs {
            let (cell, seed) = jobs[r.run];
            if (r.cell, r.seed, r.summary.seed) != (cell, seed, seed) {
                bail!(
                    "{}: run {} is cell {}, seed {}, but run {} of the sweep is cell {cell}, seed {seed}",
                    p.file,
                    r.run,
                    r.cell,
                    r.seed,
                    r.run
                );
            }
            slots[r.run] = Some((
                SweepRun {
                    cell,
                    summary: r.summary.clone(),
                },
                RunTiming {
                    cell,
                    seed,
                    wall_seconds: r.wall_seconds,
                },
            ));
        }
        part_timing.push(PartTiming {
            shard: shard.to_string(),
            threads: p.done.threads,
            wall_seconds: p.done.wall_seconds,
        });
    }
    let mut runs = Vec::with_capacity(total);
    let mut timings = Vec::with_capacity(total);
    for (i, slot) in slots.into_iter().enumerate() {
        let (r, t) = slot.with_context(|| format!("run {i} is in no part"))?;
        runs.push(r);
        timings.push(t);
    }
    let timing = Timing {
        threads: part_timing.iter().map(|p| p.threads).sum(),
        wall_seconds: part_timing
            .iter()
            .map(|p| p.wall_seconds)
            .fold(0.0, f64::max),
        runs: timings,
        parts: part_timing,
    };
    Ok(sweep::report(id, &cells, runs, timing))
}

/// A list of run indices, shortened for an error message.
fn brief(xs: &[usize]) -> String {
    let shown: Vec<String> = xs.iter().take(6).map(|x| x.to_string()).collect();
    if xs.len() > 6 {
        format!("{}, …", shown.join(", "))
    } else {
        shown.join(", ")
    }
}

/// Read, check and merge the parts named in `files` into the report of the whole sweep.
pub fn merge_files(files: &[PathBuf]) -> anyhow::Result<sweep::SweepReport> {
    let parts = files
        .iter()
        .map(|f| read_part(f))
        .collect::<anyhow::Result<Vec<_>>>()?;
    combine(parts)
}

/// `swarmstep sweep merge FILES… [--json] [--out DIR]`.
pub fn merge_command(args: &MergeArgs) -> anyhow::Result<()> {
    let report = merge_files(&args.files)?;
    sweep_out::emit(&report, args.json, args.out.as_deref())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_with_k_from_one() {
        assert_eq!(Shard::parse("2/3").expect("ok"), Shard { k: 2, n: 3 });
        for (bad, want) in [
            ("0/3", "K counts from 1"),
            ("4/3", "K is larger than N"),
            ("1/0", "N must be at least 1"),
            ("3", "is not K/N"),
            ("a/b", "is not K/N"),
        ] {
            let e = Shard::parse(bad).unwrap_err().to_string();
            assert!(e.starts_with("--shard:") && e.contains(want), "{bad}: {e}");
        }
    }

    #[test]
    fn parts_deal_every_run_once_and_balanced() {
        let total = 10;
        let n = 3;
        let mut seen = vec![0; total];
        let sizes: Vec<usize> = (1..=n)
            .map(|k| {
                let runs = Shard { k, n }.runs(total);
                for &i in &runs {
                    seen[i] += 1;
                }
                runs.len()
            })
            .collect();
        assert_eq!(seen, vec![1; total]);
        assert_eq!(sizes, [4, 3, 3]);
        assert_eq!(Shard { k: 5, n: 5 }.runs(3), Vec::<usize>::new());
    }
}
