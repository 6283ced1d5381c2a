//! The control channel of the emulator: one command per line on its standard input, one answer
//! per line on its standard output.
//!
//! ```text
//! fault <position> [code]   trigger a drive fault (default 0x2310, over-current); answer "ok"
//! status                    one "status ..." line per SubDevice, then "ok"
//! cut <position>            pull the cable in front of <position>: it and all behind it stop
//!                           seeing frames (they keep running); answer "ok"
//! reconnect                 plug every cable back; answer "ok"
//! quit                      stop the emulator
//! ```
//! Numbers are decimal or 0x-prefixed hex. A bad line is answered with "error <reason>".

/// A parsed command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlCommand {
    /// Trigger a fault with the error code on the SubDevice at the ring position.
    Fault {
        /// Ring position (0 = first).
        position: usize,
        /// CiA 402 error code for 0x603F.
        code: u16,
    },
    /// Report every SubDevice.
    Status,
    /// Cut the ring in front of the position.
    Cut {
        /// First SubDevice no longer reached.
        position: usize,
    },
    /// Reconnect the whole ring.
    Reconnect,
    /// Stop.
    Quit,
}

/// A line that is not a command.
#[derive(Debug, thiserror::Error, Clone, PartialEq, Eq)]
pub enum ControlParseError {
    /// Empty line.
    #[error("empty command")]
    Empty,
    /// Unknown first word.
    #[error("unknown command {0:?} (fault, status, cut, reconnect, quit)")]
    Unknown(String),
    /// A missing or bad argument.
    #[error("bad argument {0:?}")]
    Argument(String),
}

fn number(word: &str) -> Result<u64, ControlParseError> {
    let parsed = match word.strip_prefix("0x").or_else(|| word.strip_prefix("0X")) {
        Some(hex) => u64::from_str_radix(hex, 16),
        None => word.parse(),
    };
    parsed.map_err(|_| ControlParseError::Argument(word.to_string()))
}

impl std::str::FromStr for ControlCommand {
    type Err = ControlParseError;

    fn from_str(line: &str) -> Result<Self, Self::Err> {
        let mut words = line.split_whitespace();
        let first = words.next().ok_or(ControlParseError::Empty)?;
        let command = match first {
            "fault" => {
                let position = words
                    .next()
                    .ok_or_else(|| ControlParseError::Argument("position missing".into()))?;
                let position = usize::try_from(number(position)?)
                    .map_err(|_| ControlParseError::Argument(position.to_string()))?;
                let code = match words.next() {
                    Some(w) => u16::try_from(number(w)?)
                        .map_err(|_| ControlParseError::Argument(w.to_string()))?,
                    None => crate::drive::ERROR_CODE_OVER_CURRENT,
                };
                ControlCommand::Fault { position, code }
            }
            "status" => ControlCommand::Status,
            "cut" => {
                let w = words
                    .next()
                    .ok_or_else(|| ControlParseError::Argument("position missing".into()))?;
                let position = usize::try_from(number(w)?)
                    .map_err(|_| ControlParseError::Argument(w.to_string()))?;
                ControlCommand::Cut { position }
            }
            "reconnect" => ControlCommand::Reconnect,
            "quit" => ControlCommand::Quit,
            other => return Err(ControlParseError::Unknown(other.to_string())),
        };
        match words.next() {
            Some(extra) => Err(ControlParseError::Argument(extra.to_string())),
            None => Ok(command),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn commands_parse_with_defaults_and_hex() {
        assert_eq!(
            "fault 1".parse(),
            Ok(ControlCommand::Fault {
                position: 1,
                code: 0x2310
            })
        );
        assert_eq!(
            "fault 0 0x7500".parse(),
            Ok(ControlCommand::Fault {
                position: 0,
                code: 0x7500
            })
        );
        assert_eq!(" status ".parse(), Ok(ControlCommand::Status));
        assert_eq!("quit".parse(), Ok(ControlCommand::Quit));
        assert_eq!("cut 2".parse(), Ok(ControlCommand::Cut { position: 2 }));
        assert_eq!("reconnect".parse(), Ok(ControlCommand::Reconnect));
    }

    #[test]
    fn bad_lines_are_refused() {
        assert_eq!("".parse::<ControlCommand>(), Err(ControlParseError::Empty));
        assert!(matches!(
            "jump".parse::<ControlCommand>(),
            Err(ControlParseError::Unknown(_))
        ));
        assert!("fault".parse::<ControlCommand>().is_err());
        assert!("fault x".parse::<ControlCommand>().is_err());
        assert!("fault 1 0x10000".parse::<ControlCommand>().is_err());
        assert!("status now".parse::<ControlCommand>().is_err());
    }
}
