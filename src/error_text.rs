//! One line for an error and its causes, each said once: what both binaries print on failure.
//!
//! Many of our error messages embed their cause (`"cannot read {path}: {source}"`) so that a
//! bare `{err}` (a log line, a test assertion) says everything; anyhow's `{:#}` then appends the
//! same cause again (`... (os error 2): No such file or directory (os error 2)`). This prints each
//! cause only if the text so far does not already contain it.

use std::error::Error;

/// `err` and each of its causes not already in the text, joined by `": "`.
pub fn error_chain_text(err: &(dyn Error + 'static)) -> String {
    let mut text = err.to_string();
    let mut cause = err.source();
    while let Some(c) = cause {
        let c_text = c.to_string();
        if !c_text.is_empty() && !text.contains(&c_text) {
            text.push_str(": ");
            text.push_str(&c_text);
        }
        cause = c.source();
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("cannot read {path}: {source}")]
    struct Embeds {
        path: String,
        source: std::io::Error,
    }

    #[derive(Debug, thiserror::Error)]
    #[error("cannot start")]
    struct Bare(#[source] std::io::Error);

    #[test]
    fn an_embedded_cause_is_said_once_and_a_bare_one_is_appended() {
        let io = || std::io::Error::from_raw_os_error(libc::ENOENT);
        let embeds = anyhow::Error::new(Embeds {
            path: "x.mcap".into(),
            source: io(),
        })
        .context("replay");
        let text = error_chain_text(embeds.as_ref());
        assert_eq!(text.matches("os error 2").count(), 1, "{text}");
        assert!(text.starts_with("replay: cannot read x.mcap: "), "{text}");
        let text = error_chain_text(&Bare(io()));
        assert_eq!(text.matches("os error 2").count(), 1, "{text}");
        assert!(text.starts_with("cannot start: "), "{text}");
    }
}
