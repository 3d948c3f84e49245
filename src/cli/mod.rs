//! Command-line subcommands. Each subcommand lives in its own module with its `Args` and `run`.
//! `anyhow` is used only here, at the binary edge.
pub mod bench;
pub mod bench_session;
pub mod blind;
pub mod cansock_echo;
pub mod convert;
pub mod curves;
pub mod decode;
pub mod diagnose;
pub mod gateway;
pub mod identify;
pub mod logs;
pub mod map;
pub mod plant;
pub mod plot;
pub mod prob;
pub mod replay;
pub mod replay_offline;
pub mod sim;
pub mod stats;
pub mod sync_session;
pub mod validate;

use dogsync::daemon::DaemonError;
use dogsync::replay::ReplayError;
use dogsync_base::error::Chain;
use std::error::Error;
use std::fmt;

/// `e` as the command line reports it: each cause below the message, except that an error whose
/// message has always ended with its reason (`causes_on_its_line`: a file that cannot be read, a
/// bus that does not open, …) is printed with its causes on its line after `": "` ([`Chain`]).
pub fn as_reported(e: anyhow::Error) -> anyhow::Error {
    fn on_its_line(c: &(dyn Error + 'static)) -> bool {
        c.downcast_ref::<DaemonError>()
            .is_some_and(DaemonError::causes_on_its_line)
            || c.downcast_ref::<ReplayError>()
                .is_some_and(ReplayError::causes_on_its_line)
    }
    if !e.chain().any(on_its_line) {
        return e;
    }
    let mut texts = Vec::new();
    for c in e.chain() {
        if on_its_line(c) {
            texts.push(Chain(c).to_string());
            break;
        }
        texts.push(c.to_string());
    }
    let mut line = None;
    for text in texts.into_iter().rev() {
        line = Some(Line {
            text,
            cause: line.map(Box::new),
        });
    }
    line.map_or(e, anyhow::Error::new)
}

/// One line of a report and the line of its cause.
#[derive(Debug)]
struct Line {
    text: String,
    cause: Option<Box<Line>>,
}

impl fmt::Display for Line {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.text)
    }
}

impl Error for Line {
    fn source(&self) -> Option<&(dyn Error + 'static)> {
        self.cause.as_deref().map(|c| c as &(dyn Error + 'static))
    }
}
