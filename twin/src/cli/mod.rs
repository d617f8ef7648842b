//! The command handlers of the `twin` binary, one module per group of
//! subcommands; each holds its subcommand's clap arguments and the function
//! that runs it. The top layer: it uses the library's layers and nothing
//! uses it (`main.rs` only parses and dispatches).

pub(crate) mod check;
pub(crate) mod inspect;
pub(crate) mod lab;
pub(crate) mod run;
pub(crate) mod sweep;

use std::path::Path;

use anyhow::Context;

/// Write to stdout; a closed pipe (`twin run … | head`) is not an error.
pub(crate) fn print_stdout(text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    match std::io::stdout().lock().write_all(text.as_bytes()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(()),
    }
}

/// Write `value` as pretty JSON to `path` (the `--json` options).
pub(crate) fn write_json(path: &Path, value: &impl serde::Serialize) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    twin::io::output::write_atomic(path, text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}
