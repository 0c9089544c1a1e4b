//! Export into a path that may exist, the way `uada export` and the
//! Python package's `Dataset.export` both do it: the output's lock held,
//! an existing D4RL file replaced only with `force`, an existing Minari
//! folder replaced with `force` only once the new one is complete.

use std::path::Path;

use super::export::{export, ExportFormat, ExportOptions, ExportReport};
use crate::error::{Error, Result};

/// [`export`] into `output` with the lock and the replacement rules above.
pub fn export_to(input: &Path, output: &Path, opts: &ExportOptions, force: bool) -> Result<ExportReport> {
    let _lock = crate::lock::FileLock::acquire(output)?;
    match opts.format {
        ExportFormat::D4rl => {
            crate::lock::check_output_file(output, force)?;
            export(input, output, opts)
        }
        ExportFormat::Minari => export_folder(input, output, opts, force),
    }
}

fn export_folder(input: &Path, output: &Path, opts: &ExportOptions, force: bool) -> Result<ExportReport> {
    if !output.exists() {
        crate::lock::check_writable_folder(output.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new(".")))?;
        return export(input, output, opts);
    }
    if !force {
        return Err(Error::config(format!(
            "{}: exists; pass --force to replace it (it is replaced only once the new dataset is complete)",
            output.display()
        )));
    }
    let name = output.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let fresh = output.with_file_name(format!(".{name}.new-{}", std::process::id()));
    let old = output.with_file_name(format!(".{name}.old-{}", std::process::id()));
    let r = export(input, &fresh, opts).inspect_err(|_| {
        let _ = std::fs::remove_dir_all(&fresh);
    })?;
    std::fs::rename(output, &old).map_err(|e| Error::io(output, e))?;
    std::fs::rename(&fresh, output).map_err(|e| Error::io(output, e))?;
    std::fs::remove_dir_all(&old).map_err(|e| Error::io(&old, e))?;
    Ok(r)
}
