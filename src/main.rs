//! The `uada` command line: parses the arguments and dispatches to the
//! subcommand's handler in [`cli`].

use std::process::ExitCode;

use clap::Parser;

mod cli;

fn main() -> ExitCode {
    let cli = cli::Cli::parse();
    match cli.command.run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{}", report(&e));
            ExitCode::FAILURE
        }
    }
}

/// The error as printed: its contexts joined by ": ", and a cause of
/// several problems (a configuration's) as one indented line each.
fn report(e: &anyhow::Error) -> String {
    let parts: Vec<String> = e.chain().map(|c| c.to_string()).collect();
    let (last, outer) = parts.split_last().expect("an error has a message");
    let mut head = outer.join(": ");
    if !last.contains('\n') {
        if !head.is_empty() {
            head.push_str(": ");
        }
        return format!("error: {head}{last}");
    }
    let lines: Vec<&str> = last.lines().collect();
    let what = if head.is_empty() { String::new() } else { format!("{head}: ") };
    format!("error: {what}{} problems:\n  {}", lines.len(), lines.join("\n  "))
}
