//! [`Chain`]: an error printed with every error under it, for messages that are one line (logs,
//! report fields) where no caller walks [`std::error::Error::source`].

use std::error::Error;
use std::fmt;

/// Displays an error, then each of its sources after `": "`, outermost first; an error whose
/// Display already ends with its source's Display is not repeated.
///
/// ```
/// use dogsync_base::error::Chain;
/// #[derive(Debug, thiserror::Error)]
/// #[error("cannot read {path}")]
/// struct Read { path: String, source: std::io::Error }
/// let e = Read { path: "a.toml".into(), source: std::io::Error::other("gone") };
/// assert_eq!(Chain(&e).to_string(), "cannot read a.toml: gone");
/// ```
pub struct Chain<'a>(pub &'a (dyn Error + 'a));

impl fmt::Display for Chain<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut text = self.0.to_string();
        let mut cur = self.0.source();
        while let Some(e) = cur {
            let s = e.to_string();
            if !text.ends_with(&s) {
                text.push_str(": ");
                text.push_str(&s);
            }
            cur = e.source();
        }
        f.write_str(&text)
    }
}

#[cfg(test)]
mod tests {
    use super::Chain;

    #[derive(Debug, thiserror::Error)]
    #[error("outer {0}")]
    struct Outer(&'static str, #[source] Inner);

    #[derive(Debug, thiserror::Error)]
    #[error("inner")]
    struct Inner(#[source] std::io::Error);

    #[test]
    fn every_source_once_outermost_first() {
        let e = Outer("x", Inner(std::io::Error::other("os says no")));
        assert_eq!(Chain(&e).to_string(), "outer x: inner: os says no");
    }

    #[derive(Debug, thiserror::Error)]
    #[error("wrapped: {0}")]
    struct Repeats(#[source] std::io::Error);

    #[test]
    fn a_source_already_in_the_display_is_not_repeated() {
        let e = Repeats(std::io::Error::other("gone"));
        assert_eq!(Chain(&e).to_string(), "wrapped: gone");
    }
}
