//! The command line's self-description: help on every argument, examples
//! that parse, docs/cli.md current, and every `uada …` line of the
//! Markdown documentation accepted by the real parser.

use std::path::{Path, PathBuf};

use clap::{CommandFactory, Parser};

use crate::cli::Cli;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The words of a shell line up to its first operator, with leading
/// `VAR=value` assignments dropped; `None` when the command is not `uada`.
fn uada_words(line: &str) -> Option<Vec<String>> {
    let line = line.trim().trim_start_matches("$ ");
    let mut cut = line.len();
    for op in [" | ", " > ", " >> ", " < ", " && ", " ; ", " 2>"] {
        if let Some(i) = line.find(op) {
            cut = cut.min(i);
        }
    }
    let words = shlex::split(&line[..cut])?;
    let first = words.iter().position(|w| !w.contains('=') || w.starts_with('-'))?;
    (words.get(first).map(String::as_str) == Some("uada")).then(|| words[first..].to_vec())
}

fn parses(words: &[String]) -> Result<(), String> {
    match Cli::try_parse_from(words) {
        Ok(_) => Ok(()),
        Err(e) if matches!(e.kind(), clap::error::ErrorKind::DisplayHelp | clap::error::ErrorKind::DisplayVersion) => Ok(()),
        Err(e) => Err(e.to_string()),
    }
}

#[test]
fn every_argument_has_help_text() {
    let mut cmd = Cli::command();
    cmd.build();
    let mut missing = Vec::new();
    for sub in cmd.get_subcommands().filter(|s| s.get_name() != "help") {
        if sub.get_about().is_none() {
            missing.push(format!("uada {}: no description", sub.get_name()));
        }
        for arg in sub.get_arguments() {
            let id = arg.get_id().as_str();
            if id != "help" && id != "version" && !arg.is_hide_set() && arg.get_help().is_none() && arg.get_long_help().is_none() {
                missing.push(format!("uada {} {id}", sub.get_name()));
            }
        }
    }
    assert!(missing.is_empty(), "arguments without help text:\n{}", missing.join("\n"));
}

#[test]
fn every_subcommand_shows_two_examples_that_parse() {
    let mut cmd = Cli::command();
    cmd.build();
    let mut problems = Vec::new();
    for sub in cmd.get_subcommands().filter(|s| s.get_name() != "help") {
        let text = sub.get_after_long_help().map(|t| t.to_string()).unwrap_or_default();
        let examples: Vec<Vec<String>> = text.lines().filter_map(uada_words).collect();
        if examples.len() < 2 {
            problems.push(format!("uada {}: {} examples in its long help; expected at least 2", sub.get_name(), examples.len()));
        }
        for words in examples {
            if words.get(1).map(String::as_str) != Some(sub.get_name()) {
                problems.push(format!("uada {}: an example runs `{}`", sub.get_name(), words.join(" ")));
            }
            if let Err(e) = parses(&words) {
                problems.push(format!("uada {}: `{}` does not parse: {e}", sub.get_name(), words.join(" ")));
            }
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn cli_md_is_current() {
    let path = repo().join("docs/cli.md");
    let want = super::cli_markdown(Cli::command());
    if std::env::var_os("UADA_BLESS").is_some() {
        std::fs::write(&path, &want).expect("writing docs/cli.md");
        return;
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(have == want, "docs/cli.md is stale: regenerate it with `UADA_BLESS=1 cargo test --release --bin uada cli_md`");
}

/// The Markdown files of the documentation: README.md, CONTRIBUTING.md,
/// CHANGELOG.md and docs/*.md.
fn markdown_files() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> =
        ["README.md", "CONTRIBUTING.md", "CHANGELOG.md"].iter().map(|f| repo().join(f)).filter(|p| p.exists()).collect();
    if let Ok(rd) = std::fs::read_dir(repo().join("docs")) {
        let mut docs: Vec<PathBuf> = rd.filter_map(|e| Some(e.ok()?.path())).filter(|p| p.extension().is_some_and(|x| x == "md")).collect();
        docs.sort();
        files.extend(docs);
    }
    files
}

/// The shell lines of a Markdown file's ```sh / ```bash / ```shell /
/// ```console blocks, `\` continuations joined, with their line numbers.
fn shell_lines(path: &Path) -> Vec<(usize, String)> {
    let text = std::fs::read_to_string(path).expect("reading a Markdown file");
    let mut out = Vec::new();
    let (mut in_shell, mut in_other, mut pending): (bool, bool, Option<(usize, String)>) = (false, false, None);
    for (i, line) in text.lines().enumerate() {
        let t = line.trim_start();
        if let Some(lang) = t.strip_prefix("```") {
            if in_shell || in_other {
                in_shell = false;
                in_other = false;
            } else if matches!(lang.trim(), "sh" | "bash" | "shell" | "console") {
                in_shell = true;
            } else {
                in_other = true;
            }
            continue;
        }
        if !in_shell {
            continue;
        }
        let (start, mut acc) = pending.take().unwrap_or((i + 1, String::new()));
        match line.strip_suffix('\\') {
            Some(head) => {
                acc.push_str(head);
                acc.push(' ');
                pending = Some((start, acc));
            }
            None => {
                acc.push_str(line);
                out.push((start, acc));
            }
        }
    }
    out
}

#[test]
fn every_uada_line_of_the_docs_parses() {
    let mut problems = Vec::new();
    let mut checked = 0;
    for file in markdown_files() {
        for (line_no, line) in shell_lines(&file) {
            let Some(words) = uada_words(&line) else { continue };
            checked += 1;
            if let Err(e) = parses(&words) {
                let first = e.lines().next().unwrap_or_default().to_string();
                problems.push(format!("{}:{line_no}: `{}`: {first}", file.display(), line.trim()));
            }
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
    assert!(checked >= 10, "only {checked} `uada` lines found in the docs' shell blocks");
}

#[test]
fn the_line_reader_refuses_what_clap_refuses() {
    let words = uada_words("UADA_PYTHON=x uada run p.toml --no-such-flag").expect("a uada line");
    assert!(parses(&words).is_err());
    let words = uada_words("uada man | man -l -").expect("a uada line");
    assert_eq!(words, ["uada", "man"]);
    assert!(uada_words("cargo run --release -- run p.toml").is_none());
}
