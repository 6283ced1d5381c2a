//! The controller's control service `halc/<robot>/ctl`: iceoryx2 request-response between
//! `halc ctl` (client) and the running controller daemon (server), next to the drive contract.
//!
//! Both messages are fixed-size `#[repr(C)]` `ZeroCopySend` layouts with their text in byte
//! arrays of [`CTL_TEXT_CAPACITY`] and a length; every field a peer sets is checked before use
//! ([`CtlRequest::decode`]), so a malformed request gets a clear reply, never a panic.

use iceoryx2::prelude::ZeroCopySend;

/// Bytes of text a request or a response carries.
pub const CTL_TEXT_CAPACITY: usize = 8192;

/// Version of these layouts; a request of another version is refused.
pub const CTL_VERSION: u32 = 1;

/// What a request asks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CtlCommand {
    /// Apply a change: the text is `KEY=VALUE` lines.
    Set = 1,
    /// Report the loop's state.
    Status = 2,
}

/// A request to the controller.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("halc::CtlRequest::v1")]
pub struct CtlRequest {
    /// [`CTL_VERSION`].
    pub version: u32,
    /// A [`CtlCommand`] value.
    pub command: u32,
    /// Who asks, recorded with an applied change: a [`CtlSource`] value.
    pub source: u32,
    /// Bytes used in `text`.
    pub len: u32,
    /// For `Set`: the trajectory time [s] trajectory switches take effect at; NaN: each
    /// switched joint's next period boundary.
    pub switch_at_s: f64,
    /// For `Set`: `KEY=VALUE` assignments, one per line, UTF-8.
    pub text: [u8; CTL_TEXT_CAPACITY],
}

/// Who sends a request (the source an applied change is recorded with).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CtlSource {
    /// `halc ctl`.
    Ctl = 0,
    /// The live view's parameter panel (a client in the controller's process).
    Foxglove = 1,
}

/// How the controller answered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CtlOutcome {
    /// The change was applied (`change_id`, `cycle`), or the status is in the text.
    Ok = 0,
    /// The change was refused; the text names the key and the reason. The run is untouched.
    Refused = 1,
    /// The request was not one (version, command, length, UTF-8); the text says what.
    Malformed = 2,
    /// Accepted but not applied in time (the loop is stopping); the text says so.
    NotApplied = 3,
}

/// The controller's reply.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("halc::CtlResponse::v1")]
pub struct CtlResponse {
    /// [`CTL_VERSION`].
    pub version: u32,
    /// A [`CtlOutcome`] value.
    pub outcome: u32,
    /// The applied change's id (0 if none).
    pub change_id: u64,
    /// The loop cycle it was applied before.
    pub cycle: u64,
    /// That cycle's trajectory time [s].
    pub t_s: f64,
    /// Bytes used in `text`.
    pub len: u32,
    /// The message (a refusal's reason, the status lines), UTF-8.
    pub text: [u8; CTL_TEXT_CAPACITY],
}

/// What is wrong with a request.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CtlDecodeError {
    /// Another layout version.
    #[error("request version {got}, this controller speaks version {CTL_VERSION}")]
    Version {
        /// The request's version.
        got: u32,
    },
    /// Not a [`CtlCommand`].
    #[error("unknown command {0}")]
    Command(u32),
    /// Not a [`CtlSource`].
    #[error("unknown source {0}")]
    Source(u32),
    /// `len` beyond the text capacity.
    #[error("text length {0} is beyond the capacity of {CTL_TEXT_CAPACITY} bytes")]
    Length(u32),
    /// The text is not UTF-8.
    #[error("the text is not UTF-8")]
    NotUtf8,
}

/// Text cut to `CTL_TEXT_CAPACITY` bytes at a character boundary, with its length.
fn put_text(text: &str) -> ([u8; CTL_TEXT_CAPACITY], u32) {
    let mut end = text.len().min(CTL_TEXT_CAPACITY);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    let mut buf = [0u8; CTL_TEXT_CAPACITY];
    buf[..end].copy_from_slice(&text.as_bytes()[..end]);
    (buf, end as u32)
}

fn get_text(buf: &[u8; CTL_TEXT_CAPACITY], len: u32) -> Result<&str, CtlDecodeError> {
    let bytes = buf.get(..len as usize).ok_or(CtlDecodeError::Length(len))?;
    std::str::from_utf8(bytes).map_err(|_| CtlDecodeError::NotUtf8)
}

impl CtlRequest {
    /// A request from `source`; `None` if `text` does not fit.
    pub fn new(
        command: CtlCommand,
        source: CtlSource,
        switch_at_s: Option<f64>,
        text: &str,
    ) -> Option<Self> {
        if text.len() > CTL_TEXT_CAPACITY {
            return None;
        }
        let (text, len) = put_text(text);
        Some(Self {
            version: CTL_VERSION,
            command: command as u32,
            source: source as u32,
            len,
            switch_at_s: switch_at_s.unwrap_or(f64::NAN),
            text,
        })
    }

    /// The request's fields, checked.
    pub fn decode(&self) -> Result<DecodedCtlRequest<'_>, CtlDecodeError> {
        if self.version != CTL_VERSION {
            return Err(CtlDecodeError::Version { got: self.version });
        }
        let command = match self.command {
            1 => CtlCommand::Set,
            2 => CtlCommand::Status,
            other => return Err(CtlDecodeError::Command(other)),
        };
        let source = match self.source {
            0 => CtlSource::Ctl,
            1 => CtlSource::Foxglove,
            other => return Err(CtlDecodeError::Source(other)),
        };
        Ok(DecodedCtlRequest {
            command,
            source,
            switch_at_s: (!self.switch_at_s.is_nan()).then_some(self.switch_at_s),
            text: get_text(&self.text, self.len)?,
        })
    }
}

/// A [`CtlRequest`]'s fields, checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodedCtlRequest<'a> {
    /// What it asks.
    pub command: CtlCommand,
    /// Who asks.
    pub source: CtlSource,
    /// The stated switch time, if any [s].
    pub switch_at_s: Option<f64>,
    /// The text.
    pub text: &'a str,
}

impl CtlResponse {
    /// A reply (the text cut to the capacity).
    pub fn new(outcome: CtlOutcome, text: &str) -> Self {
        let (text, len) = put_text(text);
        Self {
            version: CTL_VERSION,
            outcome: outcome as u32,
            change_id: 0,
            cycle: 0,
            t_s: 0.0,
            len,
            text,
        }
    }

    /// The outcome (`None` for a value this version does not know) and the text.
    pub fn decode(&self) -> Result<(Option<CtlOutcome>, &str), CtlDecodeError> {
        if self.version != CTL_VERSION {
            return Err(CtlDecodeError::Version { got: self.version });
        }
        let outcome = match self.outcome {
            0 => Some(CtlOutcome::Ok),
            1 => Some(CtlOutcome::Refused),
            2 => Some(CtlOutcome::Malformed),
            3 => Some(CtlOutcome::NotApplied),
            _ => None,
        };
        Ok((outcome, get_text(&self.text, self.len)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layouts_have_their_documented_names_and_sizes() {
        // SAFETY: `type_name` only reads the type's constant name.
        let names = unsafe {
            (
                <CtlRequest as ZeroCopySend>::type_name(),
                <CtlResponse as ZeroCopySend>::type_name(),
            )
        };
        assert_eq!(names, ("halc::CtlRequest::v1", "halc::CtlResponse::v1"));
        assert_eq!(
            std::mem::size_of::<CtlRequest>(),
            16 + 8 + CTL_TEXT_CAPACITY,
            "no padding"
        );
        assert_eq!(
            std::mem::size_of::<CtlResponse>(),
            8 + 24 + 8 + CTL_TEXT_CAPACITY
        );
    }

    #[test]
    fn requests_and_responses_round_trip_and_bad_fields_are_named() {
        let text = "controller.k=[3.5, 3.5]";
        let r = CtlRequest::new(CtlCommand::Set, CtlSource::Foxglove, Some(2.0), text).unwrap();
        assert_eq!(
            r.decode().unwrap(),
            DecodedCtlRequest {
                command: CtlCommand::Set,
                source: CtlSource::Foxglove,
                switch_at_s: Some(2.0),
                text,
            }
        );
        let long = "x".repeat(CTL_TEXT_CAPACITY + 1);
        assert!(CtlRequest::new(CtlCommand::Set, CtlSource::Ctl, None, &long).is_none());
        let mut bad = r;
        bad.source = 5;
        assert_eq!(bad.decode(), Err(CtlDecodeError::Source(5)));
        let mut bad = r;
        bad.len = u32::MAX;
        assert_eq!(bad.decode(), Err(CtlDecodeError::Length(u32::MAX)));
        let mut bad = r;
        bad.command = 9;
        assert_eq!(bad.decode(), Err(CtlDecodeError::Command(9)));
        let mut bad = r;
        bad.text[0] = 0xff;
        assert_eq!(bad.decode(), Err(CtlDecodeError::NotUtf8));
        let mut bad = r;
        bad.version = 7;
        assert!(bad.decode().unwrap_err().to_string().contains("version 7"));
        let reply = CtlResponse::new(CtlOutcome::Refused, "controller.beta: must be in (0, 1)");
        assert_eq!(
            reply.decode().unwrap(),
            (
                Some(CtlOutcome::Refused),
                "controller.beta: must be in (0, 1)"
            )
        );
    }
}
