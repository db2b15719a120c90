//! The `lychee-sim` binary: parses the command line (`cli`), runs the command, and reports a failure as one line.

mod cli;

use std::process::ExitCode;

use clap::Parser;

/// Keeps glibc's heap from fragmenting over long runs (`eval`, `generate`, `train`, `ablate`; unless `MALLOC_ARENA_MAX` / `MALLOC_MMAP_THRESHOLD_` are
/// set): at most one arena per core (glibc allows 8 per core, and scene-sized buffers freed on other threads
/// fragment them), and a fixed 256 KiB mmap threshold (glibc raises its threshold each time a mapped buffer is
/// freed, up to 32 MiB, after which the multi-megabyte images and meshes of every scene land in the arenas).
/// docs/reliability.md has the memory traces with and without them.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn tune_malloc() {
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get);
    // SAFETY: mallopt only sets allocator parameters; it runs before any other thread exists (right after
    // parsing the command line).
    unsafe {
        if std::env::var_os("MALLOC_ARENA_MAX").is_none() {
            libc::mallopt(libc::M_ARENA_MAX, i32::try_from(cores).unwrap_or(i32::MAX));
        }
        if std::env::var_os("MALLOC_MMAP_THRESHOLD_").is_none() {
            libc::mallopt(libc::M_MMAP_THRESHOLD, 256 * 1024);
        }
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn tune_malloc() {}

/// Restores the default action of SIGPIPE, which Rust's runtime ignores: a command whose stdout is a pipe
/// closed early (`lychee-sim bench raycast ... | head -1`) then ends quietly, as `cat` or `grep` do, instead
/// of panicking in `println!`. Files are written through temporary files and renames, so none is left
/// half-written; lychee-sim writes to no other pipe or socket.
#[cfg(unix)]
fn restore_sigpipe() {
    // SAFETY: setting a signal's disposition to its default is async-signal-safe and runs before any thread
    // exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

#[cfg(not(unix))]
fn restore_sigpipe() {}

fn main() -> ExitCode {
    restore_sigpipe();
    let cli = match cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => e.exit(), // --help, --version
        Err(e) => {
            // One line, like every other error: clap's message, its possible values and usage, folded.
            let text = e.render().to_string();
            let parts: Vec<&str> = text
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty() && !l.starts_with("For more information"))
                .collect();
            eprintln!("{}", parts.join(" "));
            return ExitCode::from(2);
        }
    };
    // Only the long runs of many scenes: one-shot commands and `bench` keep glibc's defaults, whose dynamic mmap
    // threshold reuses a freed large buffer instead of mapping (and faulting in) a new one (docs/reliability.md).
    if cli.command.is_long_run() {
        tune_malloc();
    }
    match cli.command.run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the error and its causes.
            eprintln!("error: {}", lychee_sim::error_line(&e));
            ExitCode::FAILURE
        }
    }
}
