//! `uada completions` and `uada man`: the command line described for
//! shells and for `man`, from the same clap definitions as `--help`; and
//! docs/cli.md, rendered from them and kept current by a test.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;

/// Print a shell completion script for uada.
#[derive(clap::Args)]
#[command(after_long_help = COMPLETIONS_EXAMPLES)]
pub struct CompletionsArgs {
    /// The shell to complete for.
    #[arg(value_enum)]
    pub shell: clap_complete::Shell,
}

const COMPLETIONS_EXAMPLES: &str = "Examples:
  # bash, for every new shell
  uada completions bash > ~/.local/share/bash-completion/completions/uada

  # zsh, installed where zsh looks for completions
  uada completions zsh > ~/.zfunc/_uada";

impl CompletionsArgs {
    /// Prints the script for `cmd`, the whole command line.
    pub fn run(self, mut cmd: clap::Command) -> anyhow::Result<()> {
        clap_complete::generate(self.shell, &mut cmd, "uada", &mut std::io::stdout());
        Ok(())
    }
}

/// Write man pages (roff): uada.1 on standard output, or one page per command into a folder.
#[derive(clap::Args)]
#[command(after_long_help = MAN_EXAMPLES)]
pub struct ManArgs {
    /// Folder to write uada.1 and uada-<command>.1 into (created if missing);
    /// without it, uada.1 goes to standard output.
    #[arg(short = 'o', long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

const MAN_EXAMPLES: &str = "Examples:
  # read the top-level page now
  uada man | man -l -

  # every page, where man finds them
  uada man -o ~/.local/share/man/man1";

impl ManArgs {
    /// Writes the pages of `cmd`, the whole command line.
    pub fn run(self, mut cmd: clap::Command) -> anyhow::Result<()> {
        cmd.build();
        let Some(dir) = self.out else {
            clap_mangen::Man::new(cmd).render(&mut std::io::stdout()).context("writing the man page")?;
            return Ok(());
        };
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let mut pages = vec![("uada".to_string(), cmd.clone())];
        for sub in cmd.get_subcommands() {
            // a page's title is its name; clap keeps names as &'static str
            let name: &'static str = Box::leak(format!("uada-{}", sub.get_name()).into_boxed_str());
            pages.push((name.to_string(), sub.clone().name(name)));
        }
        for (name, page) in pages {
            let path = dir.join(format!("{name}.1"));
            let mut buf = Vec::new();
            clap_mangen::Man::new(page).render(&mut buf).with_context(|| format!("rendering {name}.1"))?;
            write_new(&path, &buf)?;
            println!("wrote {}", path.display());
        }
        Ok(())
    }
}

/// Writes a file through a temporary sibling and a rename, so a failure
/// leaves no half-written page.
fn write_new(path: &std::path::Path, bytes: &[u8]) -> anyhow::Result<()> {
    let tmp = path.with_extension("1.tmp");
    let mut f = std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    f.write_all(bytes).and_then(|_| f.sync_all()).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
}

/// docs/cli.md: every command's long help, as `uada <command> --help`
/// prints it, under a heading of its own.
#[cfg(test)]
pub fn cli_markdown(mut cmd: clap::Command) -> String {
    cmd.build();
    let mut md = String::from(
        "# Command line reference\n\n\
         Generated from the command line's own definitions (`uada <command> --help` prints the same \
         text); a test fails when this page is stale. Regenerate it with \
         `UADA_BLESS=1 cargo test --release --bin uada cli_md`.\n\n",
    );
    md.push_str("| command | what it does |\n|---|---|\n");
    for sub in cmd.get_subcommands() {
        let about = sub.get_about().map(|a| a.to_string()).unwrap_or_default();
        md.push_str(&format!("| [`uada {0}`](#uada-{0}) | {about} |\n", sub.get_name()));
    }
    md.push_str(&format!("\n## uada\n\n```text\n{}\n```\n", cmd.render_long_help().to_string().trim_end()));
    let names: Vec<String> = cmd.get_subcommands().map(|s| s.get_name().to_string()).collect();
    for name in names {
        let sub = cmd.find_subcommand_mut(&name).expect("listed above");
        md.push_str(&format!("\n## uada {name}\n\n```text\n{}\n```\n", sub.render_long_help().to_string().trim_end()));
    }
    md
}

#[cfg(test)]
mod tests;
