//! CDR (little-endian, with the 4-byte encapsulation header ROS 2 expects) encoding and
//! decoding of the messages defined in [`super::schema`], through the `cdr` crate's serde
//! serializer and deserializer (which do the CDR alignment). Fixed-size arrays are written as
//! bare elements (CDR arrays have no length prefix), so the bytes match the ros2msg schema
//! `float64[N]`. Doubles are written as their IEEE-754 bits: they round-trip exactly.

use cdr::Encapsulation;
use serde::{Deserialize, Serialize};

use super::records::{
    ChangeRecord, EventCode, EventRecord, Severity, CHANGE_TEXT_CAPACITY, EVENT_TEXT_CAPACITY,
};
use super::schema::{visit_change, visit_event, CycleRecord, FieldVisitor, LogLayout};

/// A message could not be encoded or decoded.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    /// The cdr crate failed (short buffer, bad value).
    #[error("cdr: {0}")]
    Cdr(#[from] cdr::Error),
    /// The payload does not start with the CDR little-endian encapsulation header.
    #[error("unsupported CDR encapsulation header {0:02x?} (expected little-endian CDR)")]
    Encapsulation([u8; 4]),
    /// Bytes were left over after the last field: the payload does not match the schema.
    #[error("{0} bytes left after the last field")]
    TrailingBytes(usize),
    /// A string field is longer than its capacity or not NUL-terminated UTF-8.
    #[error("string field `{0}` is malformed or longer than its capacity")]
    BadString(&'static str),
    /// A field held a value the schema does not allow.
    #[error("field `{0}` has an invalid value")]
    BadValue(&'static str),
}

fn encapsulation_header() -> [u8; 4] {
    let id = cdr::CdrLe::id();
    let opt = cdr::CdrLe::option();
    [id[0], id[1], opt[0], opt[1]]
}

struct Encoder<'a> {
    ser: cdr::Serializer<&'a mut Vec<u8>, cdr::LittleEndian>,
}

impl FieldVisitor for Encoder<'_> {
    type Error = cdr::Error;
    fn derived_time(&mut self, _: &'static str, ns: u64) -> Result<(), Self::Error> {
        // builtin_interfaces/Time { int32 sec; uint32 nanosec }, saturating beyond 2^31 s.
        let sec = (ns / 1_000_000_000).min(i32::MAX as u64) as i32;
        let nanosec = (ns % 1_000_000_000) as u32;
        sec.serialize(&mut self.ser)?;
        nanosec.serialize(&mut self.ser)
    }
    fn derived_bool(&mut self, _: &'static str, v: bool) -> Result<(), Self::Error> {
        v.serialize(&mut self.ser)
    }
    fn derived_f64(&mut self, _: &'static str, v: f64) -> Result<(), Self::Error> {
        v.serialize(&mut self.ser)
    }
    fn u64(&mut self, _: &'static str, v: &mut u64) -> Result<(), Self::Error> {
        v.serialize(&mut self.ser)
    }
    fn i64(&mut self, _: &'static str, v: &mut i64) -> Result<(), Self::Error> {
        v.serialize(&mut self.ser)
    }
    fn u32(&mut self, _: &'static str, v: &mut u32) -> Result<(), Self::Error> {
        v.serialize(&mut self.ser)
    }
    fn u8(&mut self, _: &'static str, v: &mut u8) -> Result<(), Self::Error> {
        v.serialize(&mut self.ser)
    }
    fn bool(&mut self, _: &'static str, v: &mut bool) -> Result<(), Self::Error> {
        v.serialize(&mut self.ser)
    }
    fn f64s(&mut self, _: &'static str, v: &mut [f64]) -> Result<(), Self::Error> {
        self.put_array(v)
    }
    fn u16s(&mut self, _: &'static str, v: &mut [u16]) -> Result<(), Self::Error> {
        self.put_array(v)
    }
    fn i32s(&mut self, _: &'static str, v: &mut [i32]) -> Result<(), Self::Error> {
        self.put_array(v)
    }
    fn text(
        &mut self,
        _: &'static str,
        buf: &mut [u8; EVENT_TEXT_CAPACITY],
        len: &mut u8,
    ) -> Result<(), Self::Error> {
        let s = std::str::from_utf8(&buf[..*len as usize]).unwrap_or("");
        s.serialize(&mut self.ser)
    }
    fn string(&mut self, _: &'static str, s: &mut String) -> Result<(), Self::Error> {
        self.put_string(s)
    }
}

type Reader<'r, 'b> = &'r mut &'b [u8];

impl Encoder<'_> {
    fn put_string(&mut self, s: &str) -> Result<(), cdr::Error> {
        s.serialize(&mut self.ser)
    }

    /// A fixed-size array: its elements, no length (CDR arrays, unlike sequences).
    fn put_array<T: Serialize>(&mut self, v: &[T]) -> Result<(), cdr::Error> {
        use serde::ser::{SerializeTuple, Serializer};
        let mut t = (&mut self.ser).serialize_tuple(v.len())?;
        for x in v {
            t.serialize_element(x)?;
        }
        t.end()
    }
}

struct Decoder<'r, 'b> {
    de: cdr::Deserializer<Reader<'r, 'b>, cdr::Infinite, cdr::LittleEndian>,
}

impl Decoder<'_, '_> {
    fn get<'de, T: Deserialize<'de>>(&mut self) -> Result<T, CdrError> {
        Ok(T::deserialize(&mut self.de)?)
    }
}

impl FieldVisitor for Decoder<'_, '_> {
    type Error = CdrError;
    fn derived_time(&mut self, _: &'static str, _: u64) -> Result<(), Self::Error> {
        let _sec: i32 = self.get()?;
        let _nanosec: u32 = self.get()?;
        Ok(())
    }
    fn derived_bool(&mut self, name: &'static str, _: bool) -> Result<(), Self::Error> {
        let mut b = false;
        self.bool(name, &mut b)
    }
    fn derived_f64(&mut self, _: &'static str, _: f64) -> Result<(), Self::Error> {
        let _: f64 = self.get()?;
        Ok(())
    }
    fn u64(&mut self, _: &'static str, v: &mut u64) -> Result<(), Self::Error> {
        *v = self.get()?;
        Ok(())
    }
    fn i64(&mut self, _: &'static str, v: &mut i64) -> Result<(), Self::Error> {
        *v = self.get()?;
        Ok(())
    }
    fn u32(&mut self, _: &'static str, v: &mut u32) -> Result<(), Self::Error> {
        *v = self.get()?;
        Ok(())
    }
    fn u8(&mut self, _: &'static str, v: &mut u8) -> Result<(), Self::Error> {
        *v = self.get()?;
        Ok(())
    }
    fn bool(&mut self, name: &'static str, v: &mut bool) -> Result<(), Self::Error> {
        *v = self.get().map_err(|e| match e {
            CdrError::Cdr(cdr::Error::InvalidBoolEncoding(_)) => CdrError::BadValue(name),
            other => other,
        })?;
        Ok(())
    }
    fn f64s(&mut self, _: &'static str, v: &mut [f64]) -> Result<(), Self::Error> {
        for x in v.iter_mut() {
            *x = self.get()?;
        }
        Ok(())
    }
    fn u16s(&mut self, _: &'static str, v: &mut [u16]) -> Result<(), Self::Error> {
        for x in v.iter_mut() {
            *x = self.get()?;
        }
        Ok(())
    }
    fn i32s(&mut self, _: &'static str, v: &mut [i32]) -> Result<(), Self::Error> {
        for x in v.iter_mut() {
            *x = self.get()?;
        }
        Ok(())
    }
    fn text(
        &mut self,
        name: &'static str,
        buf: &mut [u8; EVENT_TEXT_CAPACITY],
        len: &mut u8,
    ) -> Result<(), Self::Error> {
        // Read the length first and bound it, so a corrupt length cannot make us allocate.
        let n: u32 = self.get()?;
        if n == 0 || n as usize > EVENT_TEXT_CAPACITY + 1 {
            return Err(CdrError::BadString(name));
        }
        let n = n as usize - 1;
        for b in buf[..n].iter_mut() {
            *b = self.get()?;
        }
        let nul: u8 = self.get()?;
        if nul != 0 || std::str::from_utf8(&buf[..n]).is_err() {
            return Err(CdrError::BadString(name));
        }
        buf[n..].fill(0);
        *len = n as u8;
        Ok(())
    }
    fn string(&mut self, name: &'static str, s: &mut String) -> Result<(), Self::Error> {
        // The length first, bounded, so a corrupt length cannot make us allocate much.
        let n: u32 = self.get()?;
        if n == 0 || n as usize > CHANGE_TEXT_CAPACITY + 1 {
            return Err(CdrError::BadString(name));
        }
        let mut bytes = Vec::with_capacity(n as usize - 1);
        for _ in 0..n - 1 {
            bytes.push(self.get::<u8>()?);
        }
        let nul: u8 = self.get()?;
        *s = match (nul, String::from_utf8(bytes)) {
            (0, Ok(text)) => text,
            _ => return Err(CdrError::BadString(name)),
        };
        Ok(())
    }
}

fn encode_with(
    out: &mut Vec<u8>,
    f: impl FnOnce(&mut Encoder<'_>) -> Result<(), cdr::Error>,
) -> Result<(), CdrError> {
    out.clear();
    out.extend_from_slice(&encapsulation_header());
    // The serializer starts at position 0 after the header: CDR aligns relative to it.
    let mut enc = Encoder {
        ser: cdr::Serializer::new(out),
    };
    f(&mut enc)?;
    Ok(())
}

fn decode_with(
    data: &[u8],
    f: impl FnOnce(&mut Decoder<'_, '_>) -> Result<(), CdrError>,
) -> Result<(), CdrError> {
    let Some((head, body)) = data.split_first_chunk::<4>() else {
        return Err(CdrError::Cdr(cdr::Error::Io(
            std::io::ErrorKind::UnexpectedEof.into(),
        )));
    };
    if *head != encapsulation_header() {
        return Err(CdrError::Encapsulation(*head));
    }
    let mut rest: &[u8] = body;
    {
        let mut dec = Decoder {
            de: cdr::Deserializer::new(&mut rest, cdr::Infinite),
        };
        f(&mut dec)?;
    }
    if !rest.is_empty() {
        return Err(CdrError::TrailingBytes(rest.len()));
    }
    Ok(())
}

/// Encodes channel `channel` of `rec` into `out` (cleared first) for `layout`.
pub fn encode_cycle<R: CycleRecord>(
    rec: &R,
    channel: R::Channel,
    layout: LogLayout,
    out: &mut Vec<u8>,
) -> Result<(), CdrError> {
    let mut r = *rec;
    encode_with(out, |e| r.visit(channel, layout, e))
}

/// Decodes a message of channel `channel` into the fields of `rec` belonging to that channel.
pub fn decode_cycle<R: CycleRecord>(
    rec: &mut R,
    channel: R::Channel,
    layout: LogLayout,
    data: &[u8],
) -> Result<(), CdrError> {
    decode_with(data, |d| rec.visit(channel, layout, d))
}

/// Encodes an event message into `out` (cleared first).
pub fn encode_event(ev: &EventRecord, out: &mut Vec<u8>) -> Result<(), CdrError> {
    let mut e = *ev;
    encode_with(out, |enc| visit_event(&mut e, enc))
}

/// Decodes an event message.
pub fn decode_event(data: &[u8]) -> Result<EventRecord, CdrError> {
    let mut e = EventRecord::new(0, 0, EventCode::Other, Severity::Info, "");
    decode_with(data, |d| visit_event(&mut e, d))?;
    Ok(e)
}

/// Encodes a `/controller/changes` message into `out` (cleared first).
pub fn encode_change(change: &ChangeRecord, out: &mut Vec<u8>) -> Result<(), CdrError> {
    let mut c = change.clone();
    encode_with(out, |enc| visit_change(&mut c, enc))
}

/// Decodes a `/controller/changes` message.
pub fn decode_change(data: &[u8]) -> Result<ChangeRecord, CdrError> {
    let mut c = ChangeRecord::blank();
    decode_with(data, |d| visit_change(&mut c, d))?;
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::records::{ControllerCycleRecord, EventCode, PlantCycleRecord, Severity};
    use crate::record::schema::first_difference;
    use crate::record::{ControllerChannel, PlantChannel};

    fn awkward(i: usize) -> f64 {
        [
            -0.0,
            f64::MIN_POSITIVE / 3.0,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::from_bits(0x7ff8_dead_beef_0001),
            1.0 / 3.0,
            -123_456.789e-300,
            f64::MAX,
        ][i % 8]
    }

    #[test]
    fn controller_messages_round_trip_bit_for_bit() {
        let layout = LogLayout::new(3, 7).unwrap();
        let mut r = ControllerCycleRecord::zeroed(3, 7);
        r.cycle = u64::MAX - 1;
        r.lateness_ns = -5;
        r.mode = 3;
        r.flags = 0xffff_ffff;
        for i in 0..3 {
            r.q[i] = awkward(i);
            r.tau[i] = awkward(i + 3);
            r.u_l[i] = awkward(i + 5);
            r.error[i] = awkward(i + 1);
        }
        for i in 0..7 {
            r.theta_hat[i] = awkward(i);
        }
        let mut back = ControllerCycleRecord::zeroed(3, 7);
        let mut buf = Vec::new();
        for &c in ControllerCycleRecord::CHANNELS {
            encode_cycle(&r, c, layout, &mut buf).unwrap();
            assert_eq!(&buf[..4], &[0, 1, 0, 0]);
            decode_cycle(&mut back, c, layout, &buf).unwrap();
        }
        assert_eq!(first_difference(&r, &back), None);
    }

    #[test]
    fn arrays_are_aligned_after_the_encapsulation_header() {
        let layout = LogLayout::new(1, 0).unwrap();
        let mut r = PlantCycleRecord::zeroed(1);
        r.q[0] = 1.5;
        let mut buf = Vec::new();
        encode_cycle(&r, PlantChannel::State, layout, &mut buf).unwrap();
        // header(4) + Time(8) + seq(8) -> q[0] at payload offset 16, i.e. byte 20.
        assert_eq!(&buf[20..28], &1.5f64.to_le_bytes());
        assert_eq!(buf.len(), 4 + 8 + 8 + 3 * 8 + 8 + 4);
    }

    #[test]
    fn events_round_trip_and_bad_strings_are_refused() {
        let ev = EventRecord::new(7, 8, EventCode::WatchdogTrip, Severity::Fault, "no cmd ✓");
        let mut buf = Vec::new();
        encode_event(&ev, &mut buf).unwrap();
        assert_eq!(decode_event(&buf).unwrap(), ev);
        // Corrupt the string length (payload offset 8+8+8+4+1 -> aligned to 32, byte 36).
        let mut bad = buf.clone();
        bad[36..40].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(
            decode_event(&bad),
            Err(CdrError::BadString("text"))
        ));
    }

    #[test]
    fn truncated_or_padded_payloads_are_errors_not_panics() {
        let layout = LogLayout::new(2, 5).unwrap();
        let r = ControllerCycleRecord::zeroed(2, 5);
        let mut buf = Vec::new();
        encode_cycle(&r, ControllerChannel::TorqueCommand, layout, &mut buf).unwrap();
        let mut back = r;
        for cut in 0..buf.len() {
            assert!(decode_cycle(
                &mut back,
                ControllerChannel::TorqueCommand,
                layout,
                &buf[..cut]
            )
            .is_err());
        }
        buf.push(0);
        assert!(matches!(
            decode_cycle(&mut back, ControllerChannel::TorqueCommand, layout, &buf),
            Err(CdrError::TrailingBytes(1))
        ));
    }

    #[test]
    fn change_messages_round_trip_and_a_bad_string_is_refused() {
        let c = ChangeRecord {
            stamp_ns: 17,
            cycle: 20_000,
            change_id: 3,
            t_s: 20.0,
            switch_at_s: f64::NAN,
            source: "ctl".into(),
            key: "controller.k".into(),
            old_value: "[3.0, 3.0]".into(),
            new_value: "[3.5, 3.5] é".into(),
        };
        let mut buf = Vec::new();
        encode_change(&c, &mut buf).unwrap();
        let back = decode_change(&buf).unwrap();
        assert_eq!(back.switch_at_s.to_bits(), c.switch_at_s.to_bits());
        assert_eq!(
            (back.cycle, &back.key, &back.new_value),
            (c.cycle, &c.key, &c.new_value)
        );
        // The first string's length, made huge.
        let at = 4 + 8 * 6;
        buf[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(
            decode_change(&buf),
            Err(CdrError::BadString("source"))
        ));
    }
}
