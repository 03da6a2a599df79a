//! Request text echoed back: the one place that bounds what a request may put into a gRPC
//! status message or a log line.
//!
//! A client's string (a workspace signature, a name, an id) is cut to [`MAX_ECHO_CHARS`]
//! characters, with an ellipsis and the original length in bytes when it was longer, and its
//! control characters are escaped, so that neither a 15 MiB string nor a newline reaches a
//! client's metadata or the log as it came.

use std::fmt::Write as _;

/// Most characters of a request string that are echoed.
pub const MAX_ECHO_CHARS: usize = 64;

/// `input` as it may be echoed: at most [`MAX_ECHO_CHARS`] of its characters (control
/// characters escaped, e.g. `\n`), followed by `... (N bytes)` when it was longer.
///
/// ```
/// use reach_server::echo::echo;
/// assert_eq!(echo("abc"), "abc");
/// let long = "x".repeat(100);
/// assert_eq!(echo(&long), format!("{}... (100 bytes)", "x".repeat(64)));
/// assert_eq!(echo("a\nb"), "a\\nb");
/// ```
pub fn echo(input: &str) -> String {
    let mut out = String::with_capacity(input.len().min(MAX_ECHO_CHARS) + 24);
    let mut chars = input.chars();
    for c in chars.by_ref().take(MAX_ECHO_CHARS) {
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    if chars.next().is_some() {
        let _ = write!(out, "... ({} bytes)", input.len());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_input_is_echoed_whole() {
        assert_eq!(echo(""), "");
        let exact = "é".repeat(MAX_ECHO_CHARS);
        assert_eq!(echo(&exact), exact, "64 characters are not cut");
    }

    #[test]
    fn long_input_is_cut_with_its_length() {
        let big = "ab".repeat(512 * 1024); // 1 MiB
        let e = echo(&big);
        assert!(e.starts_with(&big[..MAX_ECHO_CHARS]), "{e}");
        assert!(e.ends_with("... (1048576 bytes)"), "{e}");
        assert_eq!(
            e.chars().count(),
            MAX_ECHO_CHARS + "... (1048576 bytes)".len()
        );
        // Characters, not bytes: a multi-byte character is never split.
        let wide = "é".repeat(MAX_ECHO_CHARS + 1);
        let e = echo(&wide);
        assert_eq!(
            e,
            format!("{}... ({} bytes)", "é".repeat(MAX_ECHO_CHARS), wide.len())
        );
    }

    #[test]
    fn control_characters_are_escaped() {
        assert_eq!(echo("a\nb\tc\u{1b}[31m"), "a\\nb\\tc\\u{1b}[31m");
        assert!(!echo(&"\n".repeat(1000)).contains('\n'));
    }
}
