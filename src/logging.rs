//! Where the log lines go: stderr, with colour codes only when stderr is a
//! terminal (a file or journald gets plain text), and, while the demo's
//! progress bar is drawn, above the bar rather than through it: each line
//! is written with the bar suspended (indicatif's `suspend`), so a line
//! and the bar never share a row.

use std::io::{IsTerminal, Write};

use tracing_subscriber::fmt::MakeWriter;

#[cfg(feature = "sim")]
static BAR: std::sync::Mutex<Option<indicatif::ProgressBar>> = std::sync::Mutex::new(None);

/// Log lines go around `bar` until [`release_bar`].
#[cfg(feature = "sim")]
pub fn hold_bar(bar: &indicatif::ProgressBar) {
    *BAR.lock().unwrap_or_else(|e| e.into_inner()) = Some(bar.clone());
}

/// Log lines go straight to stderr again.
#[cfg(feature = "sim")]
pub fn release_bar() {
    *BAR.lock().unwrap_or_else(|e| e.into_inner()) = None;
}

/// The log's writer: stderr, around the progress bar if one is held.
#[derive(Debug, Clone, Copy, Default)]
pub struct Stderr;

impl Write for Stderr {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.write_all(buf).map(|()| buf.len())
    }

    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        #[cfg(feature = "sim")]
        {
            let bar = BAR.lock().unwrap_or_else(|e| e.into_inner()).clone();
            if let Some(b) = bar {
                return b.suspend(|| std::io::stderr().write_all(buf));
            }
        }
        std::io::stderr().write_all(buf)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stderr().flush()
    }
}

impl<'a> MakeWriter<'a> for Stderr {
    type Writer = Stderr;

    fn make_writer(&'a self) -> Self::Writer {
        Stderr
    }
}

/// Whether log lines carry ANSI colour codes: only on a terminal, and
/// never with `NO_COLOR` set (<https://no-color.org>).
pub fn ansi() -> bool {
    std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty())
}

/// Installs the subscriber: `RUST_LOG`, else `default_filter`.
pub fn init(default_filter: &str) {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default_filter)),
        )
        .with_ansi(ansi())
        .with_writer(Stderr)
        .init();
}
