use std::path::PathBuf;

/// What went wrong loading a configuration or calibration file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The file is not valid TOML, has an unknown key, a missing key or a value of the wrong type.
    #[error("{}:{line}:{column}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line of the offending text.
        line: usize,
        /// 1-based column of the offending text.
        column: usize,
        /// What the parser says.
        message: String,
    },
    /// A value parsed but is out of its valid range.
    #[error("{}: {field} = {value}: {reason}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The field, as a dotted path (`viewpoints[2].position`).
        field: String,
        /// The value as written.
        value: String,
        /// Why it is rejected.
        reason: String,
    },
}

impl ConfigError {
    pub(crate) fn invalid(
        path: &std::path::Path,
        field: impl Into<String>,
        value: impl std::fmt::Display,
        reason: impl Into<String>,
    ) -> Self {
        ConfigError::Invalid {
            path: path.to_path_buf(),
            field: field.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }
}

/// Reads and deserialises a TOML file, mapping syntax, unknown-key and type errors to
/// [`ConfigError::Parse`] with a line and column.
pub(crate) fn read_toml<T: serde::de::DeserializeOwned>(
    path: &std::path::Path,
) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    toml::from_str(&text).map_err(|e| {
        let (line, column) = e
            .span()
            .map(|span| line_column(&text, span.start))
            .unwrap_or((1, 1));
        ConfigError::Parse {
            path: path.to_path_buf(),
            line,
            column,
            message: e.message().trim().to_string(),
        }
    })
}

fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// Small validation helpers that produce [`ConfigError::Invalid`].
pub(crate) struct Checker<'a> {
    pub path: &'a std::path::Path,
}

impl Checker<'_> {
    pub fn finite(&self, field: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(ConfigError::invalid(
                self.path,
                field,
                v,
                "must be a finite number",
            ))
        }
    }

    pub fn positive(&self, field: &str, v: f64) -> Result<f64, ConfigError> {
        self.finite(field, v)?;
        if v > 0.0 {
            Ok(v)
        } else {
            Err(ConfigError::invalid(self.path, field, v, "must be > 0"))
        }
    }

    pub fn finite_all(&self, field: &str, v: &[f64]) -> Result<(), ConfigError> {
        for (i, x) in v.iter().enumerate() {
            self.finite(&format!("{field}[{i}]"), *x)?;
        }
        Ok(())
    }
}
