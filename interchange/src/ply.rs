//! The PLY header (<http://paulbourke.net/dataformats/ply/>): the format line, the elements and their scalar
//! and list properties, and the scalar types with their binary decoding. The point-cloud reader (`detector`)
//! and the mesh reader (`scenes`) both parse headers here, then read the body their own way.

/// The largest header accepted, in bytes (real headers are a few hundred bytes).
pub const MAX_HEADER_BYTES: usize = 1 << 20;

fn err(reason: impl Into<String>) -> String {
    reason.into()
}

/// The encoding a file declares.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// `format ascii 1.0`.
    Ascii,
    /// `format binary_little_endian 1.0`.
    BinaryLittleEndian,
    /// `format binary_big_endian 1.0`.
    BinaryBigEndian,
}

/// A PLY scalar type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScalarType {
    /// `char / int8`.
    I8,
    /// `uchar / uint8`.
    U8,
    /// `short / int16`.
    I16,
    /// `ushort / uint16`.
    U16,
    /// `int / int32`.
    I32,
    /// `uint / uint32`.
    U32,
    /// `float / float32`.
    F32,
    /// `double / float64`.
    F64,
}

impl ScalarType {
    /// The type of a PLY type name (both spellings), or `None`.
    #[must_use]
    pub fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    /// Bytes a value takes in binary.
    #[must_use]
    pub fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    /// The PLY name, for errors.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::I8 => "char",
            Self::U8 => "uchar",
            Self::I16 => "short",
            Self::U16 => "ushort",
            Self::I32 => "int",
            Self::U32 => "uint",
            Self::F32 => "float",
            Self::F64 => "double",
        }
    }

    /// Whether it is an integer type.
    #[must_use]
    pub fn is_integer(self) -> bool {
        !matches!(self, Self::F32 | Self::F64)
    }

    /// The type's range, for checking ASCII integers.
    #[must_use]
    pub fn integer_range(self) -> (f64, f64) {
        match self {
            Self::I8 => (-128.0, 127.0),
            Self::U8 => (0.0, 255.0),
            Self::I16 => (-32768.0, 32767.0),
            Self::U16 => (0.0, 65535.0),
            Self::I32 => (f64::from(i32::MIN), f64::from(i32::MAX)),
            Self::U32 => (0.0, f64::from(u32::MAX)),
            Self::F32 | Self::F64 => (f64::NEG_INFINITY, f64::INFINITY),
        }
    }

    /// Decodes one value from exactly `self.size()` bytes.
    #[must_use]
    pub fn decode(self, b: &[u8], big_endian: bool) -> f64 {
        macro_rules! get {
            ($t:ty, $n:literal) => {{
                let mut a = [0u8; $n];
                a.copy_from_slice(&b[..$n]);
                if big_endian {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                }
            }};
        }
        match self {
            Self::I8 => f64::from(b[0] as i8),
            Self::U8 => f64::from(b[0]),
            Self::I16 => f64::from(get!(i16, 2)),
            Self::U16 => f64::from(get!(u16, 2)),
            Self::I32 => f64::from(get!(i32, 4)),
            Self::U32 => f64::from(get!(u32, 4)),
            Self::F32 => f64::from(get!(f32, 4)),
            Self::F64 => get!(f64, 8),
        }
    }
}

/// What a property holds.
#[derive(Clone, Copy, Debug)]
pub enum PropertyKind {
    /// One value.
    Scalar(ScalarType),
    /// A length (of type `count`) then that many values of type `item`.
    List {
        /// The length's type (an integer type).
        count: ScalarType,
        /// The values' type.
        item: ScalarType,
    },
}

/// One `property` line.
#[derive(Debug)]
pub struct Property {
    /// Its name.
    pub name: String,
    /// Its type.
    pub kind: PropertyKind,
}

/// One `element` line and its properties.
#[derive(Debug)]
pub struct Element {
    /// Its name (`vertex`, `face`, …).
    pub name: String,
    /// How many records it has.
    pub count: usize,
    /// Its properties, in record order.
    pub properties: Vec<Property>,
}

impl Element {
    /// Bytes a record takes in binary, when it has no list property.
    #[must_use]
    pub fn fixed_record_size(&self) -> Option<usize> {
        self.properties.iter().try_fold(0usize, |acc, p| match p.kind {
            PropertyKind::Scalar(t) => acc.checked_add(t.size()),
            PropertyKind::List { .. } => None,
        })
    }
}

/// A parsed PLY header.
#[derive(Debug)]
pub struct Header {
    /// The body's encoding.
    pub encoding: Encoding,
    /// The elements, in file order.
    pub elements: Vec<Element>,
    /// Offset of the first data byte.
    pub body_start: usize,
}

/// Parses the header at the start of `bytes` (up to and including `end_header`); the error is the reason.
pub fn parse_header(bytes: &[u8]) -> Result<Header, String> {
    if !(bytes.starts_with(b"ply\n") || bytes.starts_with(b"ply\r\n")) {
        return Err(err("not a PLY file (it does not start with a \"ply\" line)"));
    }
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut pos = 0;
    let mut line_number = 0;
    loop {
        let Some(len) = bytes[pos..].iter().position(|&b| b == b'\n') else {
            return Err(err("the header has no end_header line"));
        };
        let raw = &bytes[pos..pos + len];
        pos += len + 1;
        line_number += 1;
        if pos > MAX_HEADER_BYTES {
            return Err(err(format!("no end_header within the first {MAX_HEADER_BYTES} bytes")));
        }
        let line = String::from_utf8_lossy(raw);
        let mut words = line.split_whitespace();
        let keyword = words.next().unwrap_or("");
        let bad_line = || {
            let shown: String = line.chars().take(80).collect();
            err(format!("header line {line_number} is malformed: {shown:?}"))
        };
        match keyword {
            "ply" if line_number == 1 => {}
            "" | "comment" | "obj_info" => {}
            "format" => {
                let kind = words.next().ok_or_else(bad_line)?;
                let version = words.next().ok_or_else(bad_line)?;
                encoding = Some(match kind {
                    "ascii" => Encoding::Ascii,
                    "binary_little_endian" => Encoding::BinaryLittleEndian,
                    "binary_big_endian" => Encoding::BinaryBigEndian,
                    other => return Err(err(format!("unsupported format {other:?}"))),
                });
                if version != "1.0" {
                    return Err(err(format!("unsupported format version {version:?}")));
                }
            }
            "element" => {
                let name = words.next().ok_or_else(bad_line)?;
                let count = words.next().ok_or_else(bad_line)?;
                let count: usize =
                    count.parse().map_err(|_| err(format!("element {name} has an invalid count {count:?}")))?;
                elements.push(Element { name: name.to_string(), count, properties: Vec::new() });
            }
            "property" => {
                let Some(element) = elements.last_mut() else {
                    return Err(err(format!("header line {line_number}: property before any element")));
                };
                let first = words.next().ok_or_else(bad_line)?;
                let scalar = |name: &str| {
                    ScalarType::parse(name)
                        .ok_or_else(|| err(format!("unsupported type {name:?} in element {}", element.name)))
                };
                let kind = if first == "list" {
                    let count = scalar(words.next().ok_or_else(bad_line)?)?;
                    let item = scalar(words.next().ok_or_else(bad_line)?)?;
                    if !count.is_integer() {
                        return Err(err(format!(
                            "list count type of element {} must be an integer type",
                            element.name
                        )));
                    }
                    PropertyKind::List { count, item }
                } else {
                    PropertyKind::Scalar(scalar(first)?)
                };
                let name = words.next().ok_or_else(bad_line)?.to_string();
                if element.properties.iter().any(|p| p.name == name) {
                    return Err(err(format!("element {} has property {name} twice", element.name)));
                }
                element.properties.push(Property { name, kind });
            }
            "end_header" => break,
            _ => return Err(bad_line()),
        }
    }
    let encoding = encoding.ok_or_else(|| err("the header has no format line"))?;
    Ok(Header { encoding, elements, body_start: pos })
}
