//! Checks on the raw text of a configuration file, before serde_yaml sees
//! it: a size cap, a refusal of files without a single key (empty, blank,
//! comments only, a lone `null`: a truncated or clobbered file must not fly
//! all defaults), and a cap on the nesting of flow collections (`[`, `{`).
//!
//! The nesting cap exists because libyaml's scanner is quadratic in the
//! flow depth: 200 kB of `[` took over a minute of CPU before serde_yaml's
//! own recursion limit refused them (measured: docs/daemon.md,
//! "Configuration"). Here the depth is counted in one pass and the file
//! refused at the first collection past [`MAX_FLOW_DEPTH`]; whatever this
//! scanner misjudges
//! (quoting is only approximated), [`MAX_FLOW_COLLECTIONS`] bounds the
//! total count of openers anywhere in the text, so libyaml never sees more
//! than that depth (~80 ms worst case).

use irl_core::config::ConfigError;

/// Largest configuration file, bytes. The shipped ones are under 5 kB; a
/// 1000-waypoint reference fits in about 30 kB.
pub const MAX_CONFIG_BYTES: usize = 64 * 1024;
/// Deepest nesting of flow collections (`[[...]]`, `{a: [..]}`). The
/// deepest a configuration needs is 2 (a list of waypoints).
pub const MAX_FLOW_DEPTH: usize = 32;
/// Most `[` and `{` anywhere in the file, comments and strings included
/// (a 1000-waypoint reference has 1001).
pub const MAX_FLOW_COLLECTIONS: usize = 4096;

fn refuse(reason: String) -> ConfigError {
    ConfigError::Parse(reason)
}

/// Refuses a text that is too large, has no key at all, or nests flow
/// collections too deeply; linear in the size of the text.
pub fn check_text(text: &str) -> Result<(), ConfigError> {
    if text.len() > MAX_CONFIG_BYTES {
        return Err(refuse(format!(
            "the file has {} bytes, more than the {MAX_CONFIG_BYTES} a configuration may have",
            text.len()
        )));
    }
    let openers = text.bytes().filter(|b| matches!(b, b'[' | b'{')).count();
    if openers > MAX_FLOW_COLLECTIONS {
        return Err(refuse(format!(
            "{openers} `[` / `{{` in the file, more than the {MAX_FLOW_COLLECTIONS} a configuration may have"
        )));
    }
    if !has_content(text) {
        return Err(refuse(
            "the file has no key (empty, blank, only comments or `null`): refusing to fly all \
             defaults, which a truncated file would; write `{}` to mean them"
                .into(),
        ));
    }
    check_flow_depth(text)
}

/// True when some line holds more than a comment, a document marker or a
/// directive, and the whole is not a lone null scalar.
fn has_content(text: &str) -> bool {
    let mut content = String::new();
    for line in text.lines() {
        let t = line.trim();
        let marker = |m: &str| {
            t == m
                || t.strip_prefix(m)
                    .is_some_and(|r| r.starts_with([' ', '\t']) && r.trim_start().starts_with('#'))
        };
        if t.is_empty()
            || t.starts_with('#')
            || t.starts_with('%')
            || marker("---")
            || marker("...")
        {
            continue;
        }
        content.push_str(t);
        content.push('\n');
    }
    let c = content.trim();
    !(c.is_empty() || ["~", "null", "Null", "NULL"].contains(&c))
}

/// The depth of flow collections outside comments and quoted scalars
/// (approximated: a quote opens only where YAML would start a quoted
/// scalar, and ends at the end of its line at the latest, so that a
/// misjudged quote can never hide more than the rest of one line).
fn check_flow_depth(text: &str) -> Result<(), ConfigError> {
    #[derive(PartialEq)]
    enum Q {
        No,
        Single,
        Double,
    }
    let b = text.as_bytes();
    let mut q = Q::No;
    let mut depth = 0usize;
    let mut line = 1usize;
    // The last byte before this one on the line (b'\n' at its start), and
    // the last non-blank one outside quotes and comments (None: none yet),
    // and whether the line so far holds only block indicators (`-`, `?`).
    let mut prev = b'\n';
    let mut last_sig: Option<u8> = None;
    let mut only_block_indicators = true;
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c == b'\n' {
            line += 1;
            q = Q::No;
            prev = b'\n';
            last_sig = None;
            only_block_indicators = true;
            i += 1;
            continue;
        }
        match q {
            Q::Single => {
                if c == b'\'' {
                    if b.get(i + 1) == Some(&b'\'') {
                        i += 1;
                    } else {
                        q = Q::No;
                    }
                }
            }
            Q::Double => {
                if c == b'\\' && b.get(i + 1).is_some_and(|n| *n != b'\n') {
                    i += 1;
                } else if c == b'"' {
                    q = Q::No;
                }
            }
            Q::No => {
                let blank_before = matches!(prev, b' ' | b'\t' | b'\n');
                match c {
                    b'#' if blank_before => {
                        // A comment: skip to the end of the line.
                        while i + 1 < b.len() && b[i + 1] != b'\n' {
                            i += 1;
                        }
                    }
                    b'\'' | b'"' if starts_scalar(prev, last_sig, depth, only_block_indicators) => {
                        q = if c == b'\'' { Q::Single } else { Q::Double };
                    }
                    b'[' | b'{' => {
                        depth += 1;
                        if depth > MAX_FLOW_DEPTH {
                            return Err(refuse(format!(
                                "line {line}: `[` / `{{` nested {depth} deep, more than the {MAX_FLOW_DEPTH} a configuration may have"
                            )));
                        }
                    }
                    b']' | b'}' => depth = depth.saturating_sub(1),
                    _ => {}
                }
                if !matches!(c, b' ' | b'\t' | b'\r') {
                    if !matches!(c, b'-' | b'?') {
                        only_block_indicators = false;
                    }
                    last_sig = Some(c);
                }
            }
        }
        prev = c;
        i += 1;
    }
    Ok(())
}

/// Whether a quote at this point starts a quoted scalar: at the start of a
/// token (after a blank or a flow indicator) whose predecessor on the line
/// is nothing, a flow indicator, a `:` or block indicators only.
fn starts_scalar(prev: u8, last_sig: Option<u8>, depth: usize, only_block: bool) -> bool {
    if !matches!(prev, b' ' | b'\t' | b'\n' | b'[' | b'{' | b',') {
        return false;
    }
    match last_sig {
        None => true,
        Some(b'[' | b'{' | b':') => true,
        Some(b',') => depth > 0,
        Some(b'-' | b'?') => only_block,
        Some(_) => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_counts_flow_collections_outside_comments_and_quotes() {
        assert!(check_flow_depth("a: [[1, 2], [3]]\nb: {c: [1]}\n").is_ok());
        let deep = format!("a: {}{}\n", "[".repeat(33), "]".repeat(33));
        let e = check_flow_depth(&deep).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("33 deep"), "{e}");
        // Brackets in comments and quoted strings do not count.
        let quoted = format!(
            "# {}\na: \"{}\"\nb: '{}'\nc: x # {}\n",
            "[".repeat(40),
            "[".repeat(40),
            "{".repeat(40),
            "[".repeat(40)
        );
        assert!(check_flow_depth(&quoted).is_ok());
        // An apostrophe inside a plain scalar does not open a quote that
        // would hide the next line's nesting.
        let sneaky = format!("a: it's\nb: {}\n", "[".repeat(40));
        assert!(check_flow_depth(&sneaky).is_err());
        // Nor does a quote hide more than the rest of its line.
        let open = format!("a: 'x\nb: {}\n", "[".repeat(40));
        assert!(check_flow_depth(&open).is_err());
    }

    #[test]
    fn content_is_more_than_comments_and_markers() {
        for empty in [
            "",
            "\n\n",
            "# a\n  # b\n",
            "---\n# x\n...\n",
            "~\n",
            "--- # c\nnull\n",
        ] {
            assert!(!has_content(empty), "{empty:?}");
        }
        for full in ["{}", "a: 1", "---\nlink: {}\n"] {
            assert!(has_content(full), "{full:?}");
        }
    }
}
