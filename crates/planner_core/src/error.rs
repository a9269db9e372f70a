//! The core's error type: every failure names the argument at fault and what was expected.

use thiserror::Error;

/// Errors returned by the planning core.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum Error {
    /// An argument had a value outside what the call accepts.
    #[error("{arg}: expected {expected}, got {got}")]
    InvalidArgument {
        arg: &'static str,
        expected: String,
        got: String,
    },
}

impl Error {
    pub(crate) fn invalid(
        arg: &'static str,
        expected: impl Into<String>,
        got: impl ToString,
    ) -> Self {
        Error::InvalidArgument {
            arg,
            expected: expected.into(),
            got: got.to_string(),
        }
    }
}

pub type Result<T> = std::result::Result<T, Error>;
