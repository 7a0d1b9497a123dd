//! Bad input found after parsing: a command-line value or a results folder
//! that does not fit. The command line maps it to exit code 2.

/// Bad input (exit code 2); the message names the value and the fix.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct InputError(pub String);
