//! The documentation's examples, proven: every fenced `toml` block of the
//! Markdown is a pipeline or experiment file that validates, every relative
//! link resolves, and the README's headline findings table is the one the
//! committed results.csv files give.
//!
//! A deliberately partial `toml` block starts with the line
//! `# partial: merged into pipelines/NAME.toml` and is validated merged,
//! table by table and key by key, into that shipped pipeline. A block with
//! a `base` key is an experiment spec, checked as if it were a file in
//! pipelines/experiments/. `UADA_BLESS=1` rewrites the headline table.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Every Markdown file of the repository outside target/ and hidden folders.
fn markdown_files() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        let Ok(rd) = std::fs::read_dir(dir) else { return };
        let mut entries: Vec<PathBuf> = rd.filter_map(|e| Some(e.ok()?.path())).collect();
        entries.sort();
        for p in entries {
            let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            if name.starts_with('.') || ["target", "cells", "node_modules"].contains(&name.as_str()) {
                continue;
            }
            if p.is_dir() {
                walk(&p, out);
            } else if name.ends_with(".md") {
                out.push(p);
            }
        }
    }
    let mut out = Vec::new();
    walk(&repo(), &mut out);
    out
}

/// The fenced blocks of `lang` in a Markdown text: (first line number, body).
fn blocks(text: &str, lang: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    let mut open: Option<(bool, usize, String)> = None;
    for (i, line) in text.lines().enumerate() {
        let t = line.trim_start();
        if let Some(info) = t.strip_prefix("```") {
            match open.take() {
                Some((true, start, body)) => out.push((start, body)),
                Some((false, ..)) => {}
                None => open = Some((info.trim() == lang, i + 2, String::new())),
            }
            continue;
        }
        if let Some((_, _, body)) = open.as_mut() {
            body.push_str(line);
            body.push('\n');
        }
    }
    out
}

/// `over` merged into `base`: tables key by key, any other value replaced.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// The problem of one `toml` block, if any.
fn block_problem(file: &Path, line: usize, body: &str) -> Option<String> {
    let at = format!("{}:{line}", file.strip_prefix(repo()).unwrap_or(file).display());
    let mut table: toml::Table = match toml::from_str(body) {
        Ok(t) => t,
        Err(e) => return Some(format!("{at}: not TOML: {e}")),
    };
    if let Some(base) = body.lines().next().and_then(|l| l.strip_prefix("# partial: merged into ")) {
        let base_path = repo().join(base.trim());
        let text = match std::fs::read_to_string(&base_path) {
            Ok(t) => t,
            Err(e) => return Some(format!("{at}: its base {}: {e}", base_path.display())),
        };
        let mut merged: toml::Table = toml::from_str(&text).expect("a shipped pipeline is TOML");
        merge(&mut merged, table);
        table = merged;
    }
    let text = toml::to_string(&table).expect("a table serialises");
    if table.contains_key("base") {
        let path = repo().join("pipelines/experiments").join(format!(".doc-check-{}-{line}.toml", std::process::id()));
        std::fs::write(&path, &text).expect("writing the spec to check");
        let r = uada::tools::experiment::Experiment::load(&path, Some(&std::env::temp_dir().join("uada-doc-check")), None);
        let _ = std::fs::remove_file(&path);
        return r.err().map(|e| format!("{at}: experiment spec refused: {e}"));
    }
    let cfg = match uada::pipeline::config::PipelineConfig::from_toml(&text, Path::new(&at)) {
        Ok(c) => c,
        Err(e) => return Some(format!("{at}: pipeline refused: {e}")),
    };
    uada::pipeline::check(&cfg).err().map(|e| format!("{at}: pipeline refused: {e}"))
}

#[test]
fn every_toml_block_of_the_docs_validates() {
    // relative dataset paths in the blocks are the repository's
    std::env::set_current_dir(repo()).expect("cd to the repository");
    let mut problems = Vec::new();
    let mut checked = 0;
    for file in markdown_files() {
        let text = std::fs::read_to_string(&file).expect("reading Markdown");
        for (line, body) in blocks(&text, "toml") {
            checked += 1;
            if needs_bridge(&body) && crate::gym::gym_python("a MuJoCo block of the docs").is_none() {
                continue;
            }
            problems.extend(block_problem(&file, line, &body));
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
    assert!(checked >= 6, "only {checked} toml blocks found in the docs");
}

/// A block whose environment is made through the Gymnasium bridge.
fn needs_bridge(body: &str) -> bool {
    ["Hopper", "HalfCheetah", "Walker2d", "Ant"].iter().any(|e| body.contains(&format!("env = \"{e}")))
}

#[test]
fn every_relative_link_of_the_markdown_resolves() {
    let link = |s: &str| -> Vec<String> {
        let mut out = Vec::new();
        let b = s.as_bytes();
        let mut i = 0;
        while let Some(j) = s[i..].find("](") {
            let start = i + j + 2;
            let Some(end) = s[start..].find(')') else { break };
            out.push(s[start..start + end].to_string());
            i = start + end;
            if i >= b.len() {
                break;
            }
        }
        out
    };
    let mut problems = Vec::new();
    for file in markdown_files() {
        let text = std::fs::read_to_string(&file).expect("reading Markdown");
        let mut in_code = false;
        for (n, line) in text.lines().enumerate() {
            if line.trim_start().starts_with("```") {
                in_code = !in_code;
                continue;
            }
            if in_code {
                continue;
            }
            for target in link(line) {
                let target = target.split_whitespace().next().unwrap_or_default();
                if target.is_empty() || target.starts_with('#') || target.contains("://") || target.starts_with("mailto:") {
                    continue;
                }
                let path = target.split('#').next().unwrap_or_default();
                let resolved = file.parent().expect("a file has a folder").join(path);
                if !resolved.exists() {
                    problems.push(format!("{}:{}: link to `{target}`, which does not exist", file.display(), n + 1));
                }
            }
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

/// One row of a results.csv, by column name.
type Row = BTreeMap<String, String>;

fn read_csv(path: &Path) -> Vec<Row> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    lines.map(|l| header.iter().map(|h| h.to_string()).zip(l.split(',').map(str::to_string)).collect()).collect()
}

/// The columns the headline compares, as the grids carry them to every
/// task: the learner alone, S4RL-N at σ = 3e-2, S4RL-Adv at ε = 1e-3 and
/// UADA at λ = 1e-2 every batch with T = 20; the values a row must have.
type HeadlineColumn = (&'static str, &'static str, &'static [(&'static str, &'static str)]);
const HEADLINE_COLUMNS: [HeadlineColumn; 4] = [
    ("alone", "none", &[]),
    ("S4RL-N", "gaussian", &[("augment.gaussian_std", "0.03")]),
    ("S4RL-Adv", "adversarial", &[("augment.adversarial_epsilon", "0.001")]),
    ("UADA", "uada", &[("augment.lambda", "0.01"), ("augment.schedule", "every_batch"), ("augment.mc_samples", "20")]),
];

/// The grids of the headline table, each with its learner's label.
const HEADLINE_GRIDS: &[(&str, &str)] = &[
    ("results/hopper-grid/results.csv", "TD3+BC"),
    ("results/halfcheetah-grid/results.csv", "TD3+BC"),
    ("results/walker2d-grid/results.csv", "TD3+BC"),
    ("results/hopper-grid/iql/results.csv", "IQL"),
    ("results/hopper-grid/rebrac/results.csv", "ReBRAC"),
    ("results/hopper-grid/awac/results.csv", "AWAC"),
];

fn in_column(r: &Row, augmenter: &str, want: &[(&str, &str)]) -> bool {
    let swept = |k: &str| r.get(k).map(String::as_str).unwrap_or("");
    r.get("augmenter").map(String::as_str) == Some(augmenter)
        && want.iter().all(|(k, v)| match (swept(k).parse::<f64>(), v.parse::<f64>()) {
            (Ok(a), Ok(b)) => a == b,
            _ => swept(k) == *v,
        })
        && r.iter().filter(|(k, _)| k.contains('.')).all(|(k, v)| v.is_empty() || want.iter().any(|(w, _)| w == k))
}

/// The headline table: final normalised score, mean ± std over seeds (and
/// the number of seeds) of each headline column, a row per task and learner.
pub fn headline_table() -> String {
    let mut md = String::from("| task | learner | alone | +S4RL-N | +S4RL-Adv | +UADA |\n|---|---|---|---|---|---|\n");
    for (csv, label) in HEADLINE_GRIDS {
        let rows = read_csv(&repo().join(csv));
        let mut datasets: Vec<String> = Vec::new();
        for d in rows.iter().filter_map(|r| r.get("dataset")) {
            if !datasets.contains(d) {
                datasets.push(d.clone());
            }
        }
        for d in datasets {
            let mut line = format!("| {d} | {label} |");
            for (_, aug, want) in HEADLINE_COLUMNS {
                let v: Vec<f64> = rows
                    .iter()
                    .filter(|r| r.get("dataset") == Some(&d) && in_column(r, aug, want))
                    .filter_map(|r| r.get("final_score")?.parse().ok())
                    .collect();
                if v.is_empty() {
                    line.push_str(" – |");
                } else {
                    let m = v.iter().sum::<f64>() / v.len() as f64;
                    let s = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
                    line.push_str(&format!(" {m:.1} ± {s:.1} ({}) |", v.len()));
                }
            }
            md.push_str(&line);
            md.push('\n');
        }
    }
    md
}

#[test]
fn the_readme_headline_table_is_the_results_csv_files() {
    let path = repo().join("README.md");
    let text = std::fs::read_to_string(&path).expect("README.md");
    let (begin, end) = ("<!-- headline-table:begin -->\n", "<!-- headline-table:end -->");
    let (Some(a), Some(b)) = (text.find(begin), text.find(end)) else {
        panic!("README.md has no `{begin}` … `{end}` markers around its headline table");
    };
    let want = headline_table();
    let have = &text[a + begin.len()..b];
    if std::env::var_os("UADA_BLESS").is_some() {
        std::fs::write(&path, format!("{}{want}{}", &text[..a + begin.len()], &text[b..])).expect("writing README.md");
        return;
    }
    assert!(have == want, "README.md's headline table differs from results/*.csv; `UADA_BLESS=1` rewrites it.\nexpected:\n{want}");
}
