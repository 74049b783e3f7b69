//! Errors of the generator, each naming the file, the field and what to do.
//!
//! Only the CLI's `main` maps these to exit codes (see [`Error::exit_code`]).

use serde::Serialize;
use std::fmt;
use std::path::PathBuf;

/// One located problem in an input file (a spec or a CSV).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Diagnostic {
    /// The file the problem is in, as the user named it.
    pub file: String,
    /// Dotted field path inside the file, e.g. `filter.a[1]` or `input[0].format`;
    /// empty when the problem is the file as a whole.
    pub field: String,
    /// 1-based line, when known.
    pub line: Option<usize>,
    /// 1-based column, when known.
    pub column: Option<usize>,
    /// What is wrong, in one sentence.
    pub message: String,
    /// What to do about it, when there is something to say.
    pub help: Option<String>,
}

impl Diagnostic {
    /// A diagnostic without a location inside the file.
    pub fn new(
        file: impl Into<String>,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Diagnostic {
            file: file.into(),
            field: field.into(),
            line: None,
            column: None,
            message: message.into(),
            help: None,
        }
    }

    /// Adds a hint on what to do.
    pub fn with_help(mut self, help: impl Into<String>) -> Self {
        self.help = Some(help.into());
        self
    }

    /// Adds a 1-based line and column.
    pub fn at(mut self, line: usize, column: usize) -> Self {
        self.line = Some(line);
        self.column = Some(column);
        self
    }
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if let (Some(l), Some(c)) = (self.line, self.column) {
            write!(f, ":{l}:{c}")?;
        }
        if !self.field.is_empty() {
            write!(f, ": {}", self.field)?;
        }
        write!(f, ": {}", self.message)?;
        if let Some(h) = &self.help {
            write!(f, "\n  help: {h}")?;
        }
        Ok(())
    }
}

/// Everything that can go wrong in `qforge-gen`.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A spec file is malformed or describes a filter that cannot be built.
    #[error("{0}")]
    Spec(Box<Diagnostic>),
    /// A data file (CSV) is malformed.
    #[error("{0}")]
    Data(Box<Diagnostic>),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// The budget cannot be met by any design the optimizer can build.
    #[error("impossible budget: {constraint}\n  help: {needed}")]
    Impossible {
        /// The constraint that cannot be met, e.g. `budget.output_error_rms = 1e-12`.
        constraint: String,
        /// What would be needed instead.
        needed: String,
    },
    /// A design was built but failed its verification (a measured budget violation).
    #[error("check failed: {0}")]
    CheckFailed(String),
    /// An external tool (simulator, compiler) is missing or cannot be started (exit 2).
    #[error("{tool}: {message}")]
    Tool {
        /// The tool's name.
        tool: String,
        /// What went wrong and what to do.
        message: String,
    },
    /// An external tool ran and failed on the files it was given (exit 1: the check it
    /// stands for failed; the message carries the tool's own output).
    #[error("{tool} failed: {message}")]
    ToolFailed {
        /// The tool's name.
        tool: String,
        /// Its exit status and output.
        message: String,
    },
    /// Misuse of the command line or of an API (exit 2).
    #[error("{0}")]
    Usage(String),
    /// A bug in qforge: something it built itself does not hold what it must (exit 3).
    #[error("internal error: {0}\n  help: this is a qforge bug; please report it with the spec or design.json that caused it")]
    Internal(String),
}

impl Error {
    /// Exit code: 1 for a failed check (a tool that ran and failed included), 2 for bad
    /// input, usage, a missing tool or an impossible budget, 3 for an internal error (a
    /// qforge bug).
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::CheckFailed(_) | Error::ToolFailed { .. } => 1,
            Error::Internal(_) => 3,
            _ => 2,
        }
    }

    /// Wraps an I/O error with its path.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// The diagnostic, if this error has one.
    pub fn diagnostic(&self) -> Option<&Diagnostic> {
        match self {
            Error::Spec(d) | Error::Data(d) => Some(d),
            _ => None,
        }
    }
}

/// Result alias of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_codes_tell_a_failed_check_bad_input_and_a_bug_apart() {
        assert_eq!(Error::CheckFailed("x".into()).exit_code(), 1);
        assert_eq!(Error::Usage("x".into()).exit_code(), 2);
        let spec = Error::Spec(Box::new(Diagnostic::new("a.toml", "filter", "bad")));
        assert_eq!(spec.exit_code(), 2);
        let bug = Error::Internal("the lowered design is invalid".into());
        assert_eq!(bug.exit_code(), 3);
        assert_eq!(
            bug.to_string(),
            "internal error: the lowered design is invalid\n  help: this is a qforge bug; \
             please report it with the spec or design.json that caused it"
        );
    }
}
