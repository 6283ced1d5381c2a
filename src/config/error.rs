//! [`ConfigError`]: every way loading a configuration fails, each displayed as one line
//! `<origin>[:line]: <dotted.key>: <reason>, got <value>`.

/// Loading, parsing or validating a configuration failed. The first error found is reported.
///
/// `origin` is the file name as given (or [`super::BUILT_IN_ORIGIN`] /
/// [`super::COMMAND_LINE_ORIGIN`]); `key` is the dotted key path with 0-based indices, e.g.
/// `trajectory.joint[1].segment[0].period_s`; `line` (1-based) is known for errors found while
/// parsing, not for those found by validation.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read (missing, unreadable, not UTF-8).
    #[error("{origin}: cannot read config file: {io}")]
    Read {
        /// The path as given.
        origin: String,
        /// The I/O error (part of the message, so not also a `source`).
        io: std::io::Error,
    },
    /// The text is not valid TOML (includes duplicate keys).
    #[error("{origin}:{line}:{column}: TOML syntax error: {message}")]
    Syntax {
        /// The file.
        origin: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The parser's description.
        message: String,
    },
    /// A key the schema does not have.
    #[error("{origin}{}: {key}: unknown key ({expected})", at_line(*.line))]
    UnknownKey {
        /// The file.
        origin: String,
        /// 1-based line of the key, when known.
        line: Option<usize>,
        /// The unknown key's full path.
        key: String,
        /// The keys that table accepts.
        expected: String,
    },
    /// A required key is absent (the segment keys, `trajectory.joint`, a joint's `name`/`segment`).
    #[error("{origin}{}: {key}: missing required key", at_line(*.line))]
    MissingKey {
        /// The file.
        origin: String,
        /// 1-based line of the table that lacks the key, when known.
        line: Option<usize>,
        /// The missing key's full path.
        key: String,
    },
    /// A value of the wrong TOML type (a string for a number, a number for a table, ...).
    #[error("{origin}{}: {key}: wrong type: {message}", at_line(*.line))]
    WrongType {
        /// The file.
        origin: String,
        /// 1-based line of the value, when known.
        line: Option<usize>,
        /// The key.
        key: String,
        /// What was found and what was expected.
        message: String,
    },
    /// A name that is not one of the allowed values (controller kind, filter, scheduler, ...).
    #[error("{origin}{}: {key}: unknown value \"{value}\" ({expected})", at_line(*.line))]
    UnknownVariant {
        /// The file.
        origin: String,
        /// 1-based line of the value, when known.
        line: Option<usize>,
        /// The key.
        key: String,
        /// The value given.
        value: String,
        /// The allowed values.
        expected: String,
    },
    /// A value of the right type that cannot be represented (a negative count, an integer too
    /// large, ...), as reported by the parser.
    #[error("{origin}{}: {key}: {message}", at_line(*.line))]
    BadValue {
        /// The file.
        origin: String,
        /// 1-based line of the value, when known.
        line: Option<usize>,
        /// The key.
        key: String,
        /// The parser's description.
        message: String,
    },
    /// A number that must be finite is NaN or infinite.
    #[error("{origin}: {key}: must be finite, got {value}")]
    NotFinite {
        /// The file.
        origin: String,
        /// The key.
        key: String,
        /// The value given.
        value: f64,
    },
    /// A quantity that must be strictly positive is zero or negative.
    #[error("{origin}: {key}: must be > 0, got {value}")]
    NotPositive {
        /// The file.
        origin: String,
        /// The key.
        key: String,
        /// The value given, as written.
        value: String,
    },
    /// A value outside its allowed range.
    #[error("{origin}: {key}: must be {range}, got {value}")]
    OutOfRange {
        /// The file.
        origin: String,
        /// The key.
        key: String,
        /// The allowed range, e.g. `in (0, 1)`, `in [1, 99]`, `>= 0`.
        range: String,
        /// The value given, as written.
        value: String,
    },
    /// A vector with the wrong number of entries.
    #[error("{origin}: {key}: must have {expected} entries ({per}), got {got}")]
    WrongLength {
        /// The file.
        origin: String,
        /// The key.
        key: String,
        /// The required length.
        expected: usize,
        /// What the entries are, e.g. `one per joint of the two-link arm`.
        per: String,
        /// The length given.
        got: usize,
    },
    /// Gains violating the paper's sufficient condition (26) `K_i - K_l_i / (2 beta) > 0`,
    /// without `controller.allow_unproven_gains = true`.
    #[error(
        "{origin}: {key}: the paper's stability condition (26) K - K_l/(2 beta) > 0 fails for \
         joint {joint}: {k} - {k_l}/(2*{beta}) = {}; lower k_l, raise k or beta, or set \
         controller.allow_unproven_gains = true",
        short(*.margin)
    )]
    UnprovenGains {
        /// The file.
        origin: String,
        /// `controller.k_l[i]`.
        key: String,
        /// The joint's name.
        joint: String,
        /// `K_i`.
        k: f64,
        /// `K_l_i`.
        k_l: f64,
        /// `beta`.
        beta: f64,
        /// `K_i - K_l_i / (2 beta)` (<= 0).
        margin: f64,
    },
    /// A value inconsistent with the rest of the config (deadline beyond the period, a trajectory
    /// segment out of order, a bad name, ...).
    #[error("{origin}: {key}: {reason}")]
    Invalid {
        /// The file.
        origin: String,
        /// The key.
        key: String,
        /// Why, including the value given.
        reason: String,
    },
    /// A stored copy of a URDF (a log's, see [`super::UrdfSource::Stored`]) cannot be used.
    #[error("{origin}: {key}: the stored copy of {}: {source}", urdf.display())]
    StoredUrdf {
        /// The config.
        origin: String,
        /// The key naming the file.
        key: String,
        /// The URDF file the copy is of.
        urdf: std::path::PathBuf,
        /// Why it cannot be used.
        #[source]
        source: Box<crate::model::urdf::UrdfError>,
    },
}

/// `value` with at most 6 decimals and no trailing zeros (`-0.2`, not `-0.20000000000000018`).
fn short(value: f64) -> String {
    let text = format!("{value:.6}");
    let text = text.trim_end_matches('0').trim_end_matches('.');
    match text {
        "-0" => "0".to_owned(),
        _ => text.to_owned(),
    }
}

fn at_line(line: Option<usize>) -> String {
    line.map(|line| format!(":{line}")).unwrap_or_default()
}

/// The 1-based line and column of byte `offset` in `text`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text.as_bytes()[..offset.min(text.len())];
    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
    let line_start = before
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |nl| nl + 1);
    let column = String::from_utf8_lossy(&before[line_start..])
        .chars()
        .count()
        + 1;
    (line, column)
}

/// Error messages from serde are one line in practice; make sure of it.
fn one_line(message: &str) -> String {
    message.trim().replace('\n', "; ")
}

impl ConfigError {
    /// The same error without a line number: for a text halc generated itself (a change
    /// request's edited config), whose lines mean nothing to the user.
    pub(super) fn without_line(mut self) -> Self {
        match &mut self {
            ConfigError::UnknownKey { line, .. }
            | ConfigError::MissingKey { line, .. }
            | ConfigError::WrongType { line, .. }
            | ConfigError::UnknownVariant { line, .. }
            | ConfigError::BadValue { line, .. } => *line = None,
            _ => {}
        }
        self
    }

    /// A TOML syntax error at the parser's span.
    pub(super) fn syntax(origin: &str, text: &str, err: &toml::de::Error) -> Self {
        let (line, column) = line_column(text, err.span().map_or(0, |span| span.start));
        ConfigError::Syntax {
            origin: origin.to_owned(),
            line,
            column,
            message: one_line(err.message()),
        }
    }
}

/// Splits serde's "`<name>`, <rest>" message tails into the name and the rest.
fn backticked(rest: &str) -> Option<(&str, &str)> {
    let (name, tail) = rest.split_once('`')?;
    Some((name, tail.trim_start_matches(',').trim()))
}

/// Maps a deserialisation error (with the key path serde_path_to_error tracked) to its kind.
///
/// serde reports a missing field at the enclosing table, so its key is the table's path plus the
/// field name taken from serde's message; an unknown key is already the last path segment.
pub(super) fn from_deserialize_error(
    origin: &str,
    text: &str,
    err: serde_path_to_error::Error<toml::de::Error>,
) -> ConfigError {
    let path = err.path().to_string();
    let inner = err.into_inner();
    let line = inner.span().map(|span| line_column(text, span.start).0);
    let message = one_line(inner.message());
    let origin = origin.to_owned();
    let child = |name: &str| {
        if path == "." {
            name.to_owned()
        } else {
            format!("{path}.{name}")
        }
    };
    let here = if path == "." {
        "(document)".to_owned()
    } else {
        path.clone()
    };
    if let Some((field, expected)) = message.strip_prefix("unknown field `").and_then(backticked) {
        // The tracked path already ends with the unknown key (it was read before it failed).
        let key = if path.ends_with(field) {
            path.clone()
        } else {
            child(field)
        };
        return ConfigError::UnknownKey {
            origin,
            line,
            key,
            expected: expected.to_owned(),
        };
    }
    if let Some((field, _)) = message.strip_prefix("missing field `").and_then(backticked) {
        return ConfigError::MissingKey {
            origin,
            line,
            key: child(field),
        };
    }
    if let Some((value, expected)) = message
        .strip_prefix("unknown variant `")
        .and_then(backticked)
    {
        return ConfigError::UnknownVariant {
            origin,
            line,
            key: here,
            value: value.to_owned(),
            expected: expected.to_owned(),
        };
    }
    if let Some(detail) = message.strip_prefix("invalid type: ") {
        return ConfigError::WrongType {
            origin,
            line,
            key: here,
            message: detail.to_owned(),
        };
    }
    ConfigError::BadValue {
        origin,
        line,
        key: here,
        message,
    }
}

#[cfg(test)]
mod tests {
    use super::line_column;

    #[test]
    fn line_column_counts_from_one() {
        let text = "a = 1\nbé = 2\n";
        assert_eq!(line_column(text, 0), (1, 1));
        assert_eq!(line_column(text, 6), (2, 1));
        assert_eq!(line_column(text, text.find('=').unwrap()), (1, 3));
        assert_eq!(line_column(text, 10), (2, 4));
        assert_eq!(line_column(text, 1000), (3, 1));
    }
}
