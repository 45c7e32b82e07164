//! The Foxglove image schemas (`foxglove.RawImage`, `foxglove.CompressedImage`) as a
//! protobuf `FileDescriptorSet` (what MCAP's `protobuf` schema encoding stores), and a
//! hand-written encoder/decoder for their messages.
//!
//! Field numbers are those of the Foxglove schemas (`foxglove/RawImage.proto`,
//! `foxglove/CompressedImage.proto`). Messages are encoded by hand so a frame costs one
//! copy into a reused buffer and no allocation; the descriptor too (a constant), so the
//! library needs no protobuf crate: a unit test checks it byte for byte against the same
//! `FileDescriptorSet` built with `prost-types` (a dev-dependency). The independent reader test
//! (`tests/python/check_mcap.py`) decodes our messages from this descriptor alone.

/// Schema name of raw frames.
pub const RAW_IMAGE: &str = "foxglove.RawImage";
/// Schema name of MJPEG frames.
pub const COMPRESSED_IMAGE: &str = "foxglove.CompressedImage";

/// `FieldDescriptorProto.Type` values (descriptor.proto).
#[derive(Clone, Copy)]
enum FieldType {
    Int64 = 3,
    Int32 = 5,
    Fixed32 = 7,
    String = 9,
    Message = 11,
    Bytes = 12,
}

/// `FieldDescriptorProto.Label.LABEL_OPTIONAL`.
const LABEL_OPTIONAL: u64 = 1;

/// One field of a message: name, number, type (and the type's name for a message field).
type FieldSpec = (&'static str, u32, FieldType, Option<&'static str>);

/// A `FieldDescriptorProto`: name (1), number (3), label (4), type (5), type_name (6),
/// in field order, as protobuf encoders write them.
fn field_descriptor(out: &mut Vec<u8>, (name, number, ty, type_name): FieldSpec) {
    len_field(out, 1, name.as_bytes());
    key(out, 3, 0);
    varint(out, u64::from(number));
    key(out, 4, 0);
    varint(out, LABEL_OPTIONAL);
    key(out, 5, 0);
    varint(out, ty as u64);
    if let Some(t) = type_name {
        len_field(out, 6, t.as_bytes());
    }
}

/// A `FileDescriptorProto` with one message: name (1), package (2), dependency (3),
/// message_type (4: a `DescriptorProto`, name (1) and field (2)), syntax (12).
fn file_descriptor(
    out: &mut Vec<u8>,
    file: &str,
    package: &str,
    dependency: Option<&str>,
    message: &str,
    fields: &[FieldSpec],
) {
    len_field(out, 1, file.as_bytes());
    len_field(out, 2, package.as_bytes());
    if let Some(d) = dependency {
        len_field(out, 3, d.as_bytes());
    }
    let mut msg = Vec::new();
    len_field(&mut msg, 1, message.as_bytes());
    for &f in fields {
        let mut fd = Vec::new();
        field_descriptor(&mut fd, f);
        len_field(&mut msg, 2, &fd);
    }
    len_field(out, 4, &msg);
    len_field(out, 12, b"proto3");
}

/// The serialized `FileDescriptorSet` for `schema` ([`RAW_IMAGE`] or
/// [`COMPRESSED_IMAGE`]), dependencies first: `google/protobuf/timestamp.proto`, then the
/// Foxglove file. Encoded by hand (it is a constant); a test checks it byte for byte
/// against the same set built with `prost-types`.
pub fn descriptor_set(schema: &str) -> Vec<u8> {
    use FieldType::*;
    let timestamp = ("timestamp", 1, Message, Some(".google.protobuf.Timestamp"));
    let (file, message, fields): (_, _, &[FieldSpec]) = if schema == COMPRESSED_IMAGE {
        (
            "foxglove/CompressedImage.proto",
            "CompressedImage",
            &[
                timestamp,
                ("frame_id", 4, String, None),
                ("data", 2, Bytes, None),
                ("format", 3, String, None),
            ],
        )
    } else {
        (
            "foxglove/RawImage.proto",
            "RawImage",
            &[
                timestamp,
                ("frame_id", 7, String, None),
                ("width", 2, Fixed32, None),
                ("height", 3, Fixed32, None),
                ("encoding", 4, String, None),
                ("step", 5, Fixed32, None),
                ("data", 6, Bytes, None),
            ],
        )
    };
    let mut ts_file = Vec::new();
    file_descriptor(
        &mut ts_file,
        "google/protobuf/timestamp.proto",
        "google.protobuf",
        None,
        "Timestamp",
        &[("seconds", 1, Int64, None), ("nanos", 2, Int32, None)],
    );
    let mut image_file = Vec::new();
    file_descriptor(
        &mut image_file,
        file,
        "foxglove",
        Some("google/protobuf/timestamp.proto"),
        message,
        fields,
    );
    let mut set = Vec::new();
    len_field(&mut set, 1, &ts_file);
    len_field(&mut set, 1, &image_file);
    set
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn key(out: &mut Vec<u8>, field: u32, wire: u8) {
    varint(out, (u64::from(field) << 3) | u64::from(wire));
}

fn len_field(out: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    key(out, field, 2);
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

fn fixed32(out: &mut Vec<u8>, field: u32, v: u32) {
    key(out, field, 5);
    out.extend_from_slice(&v.to_le_bytes());
}

fn timestamp(out: &mut Vec<u8>, unix_ns: u64) {
    // At most two 10-byte varints and their keys: a stack buffer, no allocation.
    let mut inner = [0u8; 24];
    let mut n = 0;
    let secs = unix_ns / 1_000_000_000;
    let nanos = unix_ns % 1_000_000_000;
    for (field, v) in [(1u8, secs), (2, nanos)] {
        if v != 0 {
            inner[n] = field << 3;
            n += 1;
            let mut v = v;
            while v >= 0x80 {
                inner[n] = (v as u8) | 0x80;
                n += 1;
                v >>= 7;
            }
            inner[n] = v as u8;
            n += 1;
        }
    }
    len_field(out, 1, &inner[..n]);
}

/// What an image message carries besides its pixels.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ImageHeader {
    /// `timestamp`, ns since the Unix epoch.
    pub timestamp_unix_ns: u64,
    /// `frame_id`.
    pub frame_id: String,
    /// RawImage `width` (0 for CompressedImage).
    pub width: u32,
    /// RawImage `height` (0 for CompressedImage).
    pub height: u32,
    /// RawImage `encoding` or CompressedImage `format`.
    pub encoding: String,
    /// RawImage `step` (0 for CompressedImage).
    pub step: u32,
}

/// The fields of an image message to encode (borrowed: encoding allocates nothing).
#[derive(Debug, Clone, Copy)]
pub struct ImageFields<'a> {
    /// `timestamp`, ns since the Unix epoch.
    pub timestamp_unix_ns: u64,
    /// `frame_id`.
    pub frame_id: &'a str,
    /// RawImage `width`.
    pub width: u32,
    /// RawImage `height`.
    pub height: u32,
    /// RawImage `encoding` / CompressedImage `format`.
    pub encoding: &'a str,
    /// RawImage `step`.
    pub step: u32,
}

impl ImageHeader {
    /// Borrow as fields to encode.
    pub fn fields(&self) -> ImageFields<'_> {
        ImageFields {
            timestamp_unix_ns: self.timestamp_unix_ns,
            frame_id: &self.frame_id,
            width: self.width,
            height: self.height,
            encoding: &self.encoding,
            step: self.step,
        }
    }
}

/// Encode a `foxglove.RawImage` into `out` (cleared first).
pub fn encode_raw_image(out: &mut Vec<u8>, header: &ImageFields<'_>, data: &[u8]) {
    out.clear();
    timestamp(out, header.timestamp_unix_ns);
    fixed32(out, 2, header.width);
    fixed32(out, 3, header.height);
    len_field(out, 4, header.encoding.as_bytes());
    fixed32(out, 5, header.step);
    len_field(out, 6, data);
    len_field(out, 7, header.frame_id.as_bytes());
}

/// Encode a `foxglove.CompressedImage` into `out` (cleared first).
pub fn encode_compressed_image(out: &mut Vec<u8>, header: &ImageFields<'_>, data: &[u8]) {
    out.clear();
    timestamp(out, header.timestamp_unix_ns);
    len_field(out, 2, data);
    len_field(out, 3, header.encoding.as_bytes());
    len_field(out, 4, header.frame_id.as_bytes());
}

/// A message that is not the protobuf it claims to be.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("malformed {schema} message: {reason}")]
pub struct ProtoError {
    /// Schema name.
    pub schema: &'static str,
    /// What is wrong.
    pub reason: &'static str,
}

struct Cursor<'a> {
    buf: &'a [u8],
    pos: usize,
    schema: &'static str,
}

impl<'a> Cursor<'a> {
    fn err(&self, reason: &'static str) -> ProtoError {
        ProtoError {
            schema: self.schema,
            reason,
        }
    }

    fn varint(&mut self) -> Result<u64, ProtoError> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let b = *self.buf.get(self.pos).ok_or(self.err("truncated varint"))?;
            self.pos += 1;
            v |= u64::from(b & 0x7F) << shift;
            if b < 0x80 {
                return Ok(v);
            }
        }
        Err(self.err("varint longer than 10 bytes"))
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], ProtoError> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.buf.len())
            .ok_or(self.err("field runs past the end"))?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    /// Next field: (number, value).
    fn field(&mut self) -> Result<Option<(u64, Value<'a>)>, ProtoError> {
        if self.pos >= self.buf.len() {
            return Ok(None);
        }
        let k = self.varint()?;
        let value = match k & 7 {
            0 => Value::Varint(self.varint()?),
            1 => Value::Fixed(u64::from_le_bytes(
                self.take(8)?.try_into().map_err(|_| self.err("fixed64"))?,
            )),
            2 => {
                let n = usize::try_from(self.varint()?).map_err(|_| self.err("length"))?;
                Value::Bytes(self.take(n)?)
            }
            5 => Value::Fixed(u64::from(u32::from_le_bytes(
                self.take(4)?.try_into().map_err(|_| self.err("fixed32"))?,
            ))),
            _ => return Err(self.err("unsupported wire type")),
        };
        Ok(Some((k >> 3, value)))
    }
}

enum Value<'a> {
    Varint(u64),
    Fixed(u64),
    Bytes(&'a [u8]),
}

fn decode_timestamp(bytes: &[u8], schema: &'static str) -> Result<u64, ProtoError> {
    let mut c = Cursor {
        buf: bytes,
        pos: 0,
        schema,
    };
    let (mut secs, mut nanos) = (0u64, 0u64);
    while let Some((n, v)) = c.field()? {
        match (n, v) {
            (1, Value::Varint(s)) => secs = s,
            (2, Value::Varint(ns)) => nanos = ns,
            _ => {}
        }
    }
    Ok(secs.saturating_mul(1_000_000_000).saturating_add(nanos))
}

/// Decode a RawImage (`compressed == false`) or CompressedImage: its header and the byte
/// range of its `data` within `msg`.
pub fn decode_image(
    msg: &[u8],
    compressed: bool,
) -> Result<(ImageHeader, std::ops::Range<usize>), ProtoError> {
    let schema = if compressed {
        COMPRESSED_IMAGE
    } else {
        RAW_IMAGE
    };
    let mut c = Cursor {
        buf: msg,
        pos: 0,
        schema,
    };
    let mut h = ImageHeader::default();
    let mut data = 0..0;
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    while let Some((n, v)) = c.field()? {
        match (compressed, n, v) {
            (_, 1, Value::Bytes(b)) => h.timestamp_unix_ns = decode_timestamp(b, schema)?,
            (false, 2, Value::Fixed(x)) => h.width = x as u32,
            (false, 3, Value::Fixed(x)) => h.height = x as u32,
            (false, 4, Value::Bytes(b)) | (true, 3, Value::Bytes(b)) => h.encoding = text(b),
            (false, 5, Value::Fixed(x)) => h.step = x as u32,
            (false, 7, Value::Bytes(b)) | (true, 4, Value::Bytes(b)) => h.frame_id = text(b),
            (false, 6, Value::Bytes(b)) | (true, 2, Value::Bytes(b)) => {
                data = (c.pos - b.len())..c.pos;
            }
            _ => {}
        }
    }
    Ok((h, data))
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;
    use prost_types::field_descriptor_proto::{Label, Type};
    use prost_types::{
        DescriptorProto, FieldDescriptorProto, FileDescriptorProto, FileDescriptorSet,
    };

    #[test]
    fn raw_image_round_trips() {
        let h = ImageHeader {
            timestamp_unix_ns: 1_700_000_000_123_456_789,
            frame_id: "cam0".into(),
            width: 640,
            height: 480,
            encoding: "yuyv".into(),
            step: 1280,
        };
        let mut out = Vec::new();
        encode_raw_image(&mut out, &h.fields(), &[1, 2, 3]);
        let (got, range) = decode_image(&out, false).unwrap();
        assert_eq!(got, h);
        assert_eq!(&out[range], &[1, 2, 3]);
        let c = ImageHeader {
            encoding: "jpeg".into(),
            width: 0,
            height: 0,
            step: 0,
            ..h
        };
        encode_compressed_image(&mut out, &c.fields(), &[9; 300]);
        let (got, range) = decode_image(&out, true).unwrap();
        assert_eq!(got, c);
        assert_eq!(&out[range], &[9; 300][..]);
    }

    #[test]
    fn truncated_messages_are_errors() {
        let mut out = Vec::new();
        encode_raw_image(&mut out, &ImageHeader::default().fields(), &[5; 50]);
        for cut in 1..out.len() {
            // Either an error or a (shorter) header: never a panic, never data past the end.
            if let Ok((_, r)) = decode_image(&out[..cut], false) {
                assert!(r.end <= cut);
            }
        }
    }

    // The descriptor as prost-types builds it: well-formed by construction.
    fn field(name: &str, number: i32, ty: Type, type_name: Option<&str>) -> FieldDescriptorProto {
        FieldDescriptorProto {
            name: Some(name.to_string()),
            number: Some(number),
            label: Some(Label::Optional as i32),
            r#type: Some(ty as i32),
            type_name: type_name.map(str::to_string),
            json_name: None,
            ..Default::default()
        }
    }

    fn timestamp_file() -> FileDescriptorProto {
        FileDescriptorProto {
            name: Some("google/protobuf/timestamp.proto".into()),
            package: Some("google.protobuf".into()),
            message_type: vec![DescriptorProto {
                name: Some("Timestamp".into()),
                field: vec![
                    field("seconds", 1, Type::Int64, None),
                    field("nanos", 2, Type::Int32, None),
                ],
                ..Default::default()
            }],
            syntax: Some("proto3".into()),
            ..Default::default()
        }
    }

    fn image_file(schema: &str) -> FileDescriptorProto {
        let ts = field(
            "timestamp",
            1,
            Type::Message,
            Some(".google.protobuf.Timestamp"),
        );
        let (file, message, fields) = if schema == COMPRESSED_IMAGE {
            (
                "foxglove/CompressedImage.proto",
                "CompressedImage",
                vec![
                    ts,
                    field("frame_id", 4, Type::String, None),
                    field("data", 2, Type::Bytes, None),
                    field("format", 3, Type::String, None),
                ],
            )
        } else {
            (
                "foxglove/RawImage.proto",
                "RawImage",
                vec![
                    ts,
                    field("frame_id", 7, Type::String, None),
                    field("width", 2, Type::Fixed32, None),
                    field("height", 3, Type::Fixed32, None),
                    field("encoding", 4, Type::String, None),
                    field("step", 5, Type::Fixed32, None),
                    field("data", 6, Type::Bytes, None),
                ],
            )
        };
        FileDescriptorProto {
            name: Some(file.into()),
            package: Some("foxglove".into()),
            dependency: vec!["google/protobuf/timestamp.proto".into()],
            message_type: vec![DescriptorProto {
                name: Some(message.into()),
                field: fields,
                ..Default::default()
            }],
            syntax: Some("proto3".into()),
            ..Default::default()
        }
    }

    #[test]
    fn the_hand_encoded_descriptor_is_what_prost_types_encodes() {
        for schema in [RAW_IMAGE, COMPRESSED_IMAGE] {
            let expected = FileDescriptorSet {
                file: vec![timestamp_file(), image_file(schema)],
            }
            .encode_to_vec();
            assert_eq!(descriptor_set(schema), expected, "{schema}");
        }
    }

    #[test]
    fn descriptor_parses_back() {
        for schema in [RAW_IMAGE, COMPRESSED_IMAGE] {
            let set = FileDescriptorSet::decode(&descriptor_set(schema)[..]).unwrap();
            assert_eq!(set.file.len(), 2);
            assert_eq!(set.file[1].package(), "foxglove");
        }
    }
}
