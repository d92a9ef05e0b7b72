//! Input files (configuration and scenarios): reading them within bounds,
//! the error that names the file and line at fault, and the one
//! table-driven check of every number against its documented range
//! (docs/scenarios.md, "Ranges").
//!
//! A document is flattened into [`Entry`]s, one per table, array and value,
//! each with its path (`vehicle.mass_kg`, `road[1].burckhardt[0]`) and the
//! byte offset where it starts; [`check`] then applies a table of
//! [`Range`]s and array [`Shape`]s to them, and requires every float to be
//! finite whether the table names it or not.

use std::fmt;
use std::io::Read;
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

/// Largest input file read, in bytes (1 MiB; the shipped files are a few KiB).
pub const MAX_INPUT_BYTES: u64 = 1 << 20;

/// An input file (configuration or scenario) that could not be used: the
/// file, and for a content error the line and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The path is not a regular file (a FIFO, a device, a directory).
    #[error("{path}: {kind}, not a regular file: give a TOML file")]
    NotAFile {
        /// The path.
        path: PathBuf,
        /// What it is instead, e.g. "a FIFO".
        kind: &'static str,
    },
    /// The file is larger than [`MAX_INPUT_BYTES`].
    #[error("{path}: larger than the {limit_bytes}-byte limit of an input file")]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// The limit.
        limit_bytes: u64,
    },
    /// The file is not valid TOML of its kind, or a value is out of range.
    #[error("{path}:{line}: {message}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// 1-based line of the problem.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

impl InputError {
    /// Bad input: exit code 2.
    pub fn exit_code(&self) -> u8 {
        2
    }
}

/// 1-based line of byte offset `pos` in `text`.
pub fn line_of(text: &str, pos: usize) -> usize {
    let bytes = text.as_bytes();
    bytes[..pos.min(bytes.len())].iter().filter(|b| **b == b'\n').count() + 1
}

/// What a path is when it is not a regular file.
fn special_kind(file_type: std::fs::FileType) -> Option<&'static str> {
    if file_type.is_file() {
        None
    } else if file_type.is_dir() {
        Some("a directory")
    } else if file_type.is_fifo() {
        Some("a FIFO")
    } else if file_type.is_char_device() {
        Some("a character device")
    } else if file_type.is_block_device() {
        Some("a block device")
    } else if file_type.is_socket() {
        Some("a socket")
    } else {
        Some("a special file")
    }
}

/// Reads an input file as text: a regular file of at most
/// [`MAX_INPUT_BYTES`], in UTF-8. FIFOs, devices and directories are refused
/// before they are opened (and, should the path change in between, the
/// non-blocking open and a second check on the open file refuse them
/// without waiting for a writer); the read is bounded whatever the metadata
/// says.
pub fn read_text(path: &Path) -> Result<String, InputError> {
    read_text_limited(path, MAX_INPUT_BYTES)
}

/// [`read_text`] with another size limit (a rig's DBC may be larger than a
/// scenario).
pub fn read_text_limited(path: &Path, limit_bytes: u64) -> Result<String, InputError> {
    let io = |source| InputError::Io { path: path.into(), source };
    let refuse = |meta: &std::fs::Metadata| match special_kind(meta.file_type()) {
        Some(kind) => Err(InputError::NotAFile { path: path.into(), kind }),
        None if meta.len() > limit_bytes => Err(InputError::TooLarge { path: path.into(), limit_bytes }),
        None => Ok(()),
    };
    refuse(&std::fs::metadata(path).map_err(io)?)?;
    let file = std::fs::OpenOptions::new().read(true).custom_flags(libc::O_NONBLOCK).open(path).map_err(io)?;
    refuse(&file.metadata().map_err(io)?)?;
    let mut bytes = Vec::new();
    file.take(limit_bytes + 1).read_to_end(&mut bytes).map_err(io)?;
    if bytes.len() as u64 > limit_bytes {
        return Err(InputError::TooLarge { path: path.into(), limit_bytes });
    }
    String::from_utf8(bytes).map_err(|e| {
        let valid = e.utf8_error().valid_up_to();
        let line = e.as_bytes()[..valid].iter().filter(|b| **b == b'\n').count() + 1;
        InputError::Invalid { path: path.into(), line, message: "not UTF-8 text".into() }
    })
}

/// A TOML input file read and parsed into `T`, with the lines of its keys.
#[derive(Debug)]
pub struct TomlFile<T> {
    /// The parsed file.
    pub value: T,
    text: String,
    entries: Vec<Entry>,
}

impl<T> TomlFile<T> {
    /// 1-based line of a key path (e.g. `case[2].scenario`), or of the
    /// nearest enclosing table written in the file; 0 when none is.
    pub fn line(&self, key: &str) -> usize {
        offset_of(&self.entries, key).map_or(0, |o| line_of(&self.text, o))
    }
}

/// Reads a TOML input file ([`read_text`]) and parses it into `T`; a syntax
/// or schema error names the file and line.
pub fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<TomlFile<T>, InputError> {
    let text = read_text(path)?;
    let entries = entries_of_text(&text).map_err(|(pos, message)| InputError::Invalid {
        path: path.into(),
        line: line_of(&text, pos),
        message,
    })?;
    let value: T = toml::from_str(&text).map_err(|e| InputError::Invalid {
        path: path.into(),
        line: e.span().map_or(0, |s| line_of(&text, s.start)),
        message: e.message().trim().to_string(),
    })?;
    Ok(TomlFile { value, text, entries })
}

/// One end of a [`Range`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bound {
    /// The end is allowed.
    Incl(f64),
    /// The end is not allowed.
    Excl(f64),
}

/// The documented physical range of the numbers at one key.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    /// The key's path: dotted tables, `[]` for any array index, `[n]` for
    /// the n-th element, e.g. `vehicle.mass_kg`, `road[].burckhardt[0]`.
    pub key: &'static str,
    /// Lower end.
    pub lo: Bound,
    /// Upper end.
    pub hi: Bound,
    /// Unit, "" for a pure number.
    pub unit: &'static str,
}

impl Range {
    /// `[lo, hi]`.
    pub const fn closed(key: &'static str, lo: f64, hi: f64, unit: &'static str) -> Self {
        Self { key, lo: Bound::Incl(lo), hi: Bound::Incl(hi), unit }
    }

    /// `(lo, hi]`: above `lo`, up to `hi`.
    pub const fn above(key: &'static str, lo: f64, hi: f64, unit: &'static str) -> Self {
        Self { key, lo: Bound::Excl(lo), hi: Bound::Incl(hi), unit }
    }

    /// Whether `v` is within the range (never for NaN).
    pub fn contains(&self, v: f64) -> bool {
        let lo_ok = match self.lo {
            Bound::Incl(lo) => v >= lo,
            Bound::Excl(lo) => v > lo,
        };
        let hi_ok = match self.hi {
            Bound::Incl(hi) => v <= hi,
            Bound::Excl(hi) => v < hi,
        };
        lo_ok && hi_ok
    }
}

impl fmt::Display for Range {
    /// `[500, 20000] kg`, `(0, 3]`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (open, lo) = match self.lo {
            Bound::Incl(v) => ('[', v),
            Bound::Excl(v) => ('(', v),
        };
        let (close, hi) = match self.hi {
            Bound::Incl(v) => (']', v),
            Bound::Excl(v) => (')', v),
        };
        write!(f, "{open}{}, {}{close}", number(lo), number(hi))?;
        if !self.unit.is_empty() {
            write!(f, " {}", self.unit)?;
        }
        Ok(())
    }
}

/// A number as a user reads it: `2337`, `0.385`, `1e300`, `1e-9`, `NaN`.
pub fn number(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-3..1e6).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        v.to_string()
    }
}

/// The rows of a markdown table of `ranges`: key, range, unit.
pub fn ranges_markdown(ranges: &[Range]) -> String {
    let mut out = String::from("| key | allowed | unit |\n|---|---|---|\n");
    for r in ranges {
        let unit = if r.unit.is_empty() { "-" } else { r.unit };
        let bare = Range { unit: "", ..*r };
        out.push_str(&format!("| `{}` | {bare} | {unit} |\n", r.key));
    }
    out
}

/// An array that must have exactly `len` elements.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shape {
    /// The array's path, as in [`Range::key`].
    pub key: &'static str,
    /// Its length.
    pub len: usize,
}

/// What one [`Entry`] of a document is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Leaf {
    /// A float or an integer.
    Number(f64),
    /// An array (of values or of tables) and its length.
    Array(usize),
    /// A table.
    Table,
    /// A string, bool or date.
    Other,
}

/// One table, array or value of a document.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    /// Its path, e.g. `controller.actuator.torque_map.a[1][2]`.
    pub path: String,
    /// Byte offset where it starts in the text, if it is written there.
    pub offset: Option<usize>,
    /// What it is.
    pub leaf: Leaf,
}

/// Every table, array and value of TOML `text` with its offset, in
/// document order; a syntax error as its offset and message.
pub fn entries_of_text(text: &str) -> Result<Vec<Entry>, (usize, String)> {
    let doc = toml_edit::ImDocument::parse(text)
        .map_err(|e| (e.span().map_or(0, |s| s.start), e.message().trim().to_string()))?;
    let mut out = Vec::new();
    walk_item(doc.as_item(), String::new(), &mut out);
    Ok(out)
}

fn child(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

fn walk_item(item: &toml_edit::Item, path: String, out: &mut Vec<Entry>) {
    use toml_edit::Item;
    match item {
        Item::None => {}
        Item::Value(v) => walk_value(v, path, out),
        Item::Table(t) => {
            if !path.is_empty() {
                out.push(Entry { path: path.clone(), offset: t.span().map(|s| s.start), leaf: Leaf::Table });
            }
            for (k, it) in t.iter() {
                walk_item(it, child(&path, k), out);
            }
        }
        Item::ArrayOfTables(a) => {
            out.push(Entry { path: path.clone(), offset: a.span().map(|s| s.start), leaf: Leaf::Array(a.len()) });
            for (i, t) in a.iter().enumerate() {
                let p = format!("{path}[{i}]");
                out.push(Entry { path: p.clone(), offset: t.span().map(|s| s.start), leaf: Leaf::Table });
                for (k, it) in t.iter() {
                    walk_item(it, child(&p, k), out);
                }
            }
        }
    }
}

fn walk_value(v: &toml_edit::Value, path: String, out: &mut Vec<Entry>) {
    use toml_edit::Value;
    let offset = v.span().map(|s| s.start);
    let leaf = match v {
        Value::Float(f) => Leaf::Number(*f.value()),
        Value::Integer(i) => Leaf::Number(*i.value() as f64),
        Value::Array(a) => Leaf::Array(a.len()),
        Value::InlineTable(_) => Leaf::Table,
        Value::String(_) | Value::Boolean(_) | Value::Datetime(_) => Leaf::Other,
    };
    out.push(Entry { path: path.clone(), offset, leaf });
    match v {
        Value::Array(a) => {
            for (i, e) in a.iter().enumerate() {
                walk_value(e, format!("{path}[{i}]"), out);
            }
        }
        Value::InlineTable(t) => {
            for (k, e) in t.iter() {
                walk_value(e, child(&path, k), out);
            }
        }
        _ => {}
    }
}

/// Every table, array and value of a parsed TOML value (offsets unknown):
/// the values a run will use, defaults and derived values included.
pub fn entries_of_value(value: &toml::Value) -> Vec<Entry> {
    let mut out = Vec::new();
    walk_toml(value, String::new(), &mut out);
    out
}

fn walk_toml(v: &toml::Value, path: String, out: &mut Vec<Entry>) {
    use toml::Value;
    let leaf = match v {
        Value::Float(f) => Leaf::Number(*f),
        Value::Integer(i) => Leaf::Number(*i as f64),
        Value::Array(a) => Leaf::Array(a.len()),
        Value::Table(_) => Leaf::Table,
        Value::String(_) | Value::Boolean(_) | Value::Datetime(_) => Leaf::Other,
    };
    if !path.is_empty() {
        out.push(Entry { path: path.clone(), offset: None, leaf });
    }
    match v {
        Value::Array(a) => {
            for (i, e) in a.iter().enumerate() {
                walk_toml(e, format!("{path}[{i}]"), out);
            }
        }
        Value::Table(t) => {
            for (k, e) in t {
                walk_toml(e, child(&path, k), out);
            }
        }
        _ => {}
    }
}

/// Whether `path` is one of the paths `pattern` names (`[]`: any index).
pub fn matches(pattern: &str, path: &str) -> bool {
    let (mut p, mut s) = (pattern.as_bytes(), path.as_bytes());
    loop {
        if p.starts_with(b"[]") && s.first() == Some(&b'[') {
            let Some(close) = s.iter().position(|c| *c == b']') else { return false };
            (p, s) = (&p[2..], &s[close + 1..]);
            continue;
        }
        match (p.split_first(), s.split_first()) {
            (None, None) => return true,
            (Some((a, pr)), Some((b, sr))) if a == b => (p, s) = (pr, sr),
            _ => return false,
        }
    }
}

/// A path as a user reads it: `[controller.actuator] kp_v_per_a`, or the
/// whole path inside arrays of tables (`road[1].burckhardt[0]`).
pub fn display_path(path: &str) -> String {
    match path.rfind('.') {
        Some(i) if !path[..i].contains('[') => format!("[{}] {}", &path[..i], &path[i + 1..]),
        _ => path.to_string(),
    }
}

/// A value that breaks its rule: where, and what is wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct Violation {
    /// The path of the value.
    pub path: String,
    /// Its offset in the text, if it is written there.
    pub offset: Option<usize>,
    /// What is wrong, naming the key, the value and the range.
    pub message: String,
}

fn violation(e: &Entry, ranges: &[Range], shapes: &[Shape]) -> Option<Violation> {
    let at = |message| Some(Violation { path: e.path.clone(), offset: e.offset, message });
    let name = display_path(&e.path);
    match e.leaf {
        Leaf::Number(v) => {
            let range = ranges.iter().find(|r| matches(r.key, &e.path));
            let n = number(v);
            match range {
                Some(r) if !v.is_finite() => at(format!("{name} = {n} is not a finite number: must be within {r}")),
                Some(r) if !r.contains(v) => at(format!("{name} = {n} is out of range: must be within {r}")),
                None if !v.is_finite() => at(format!("{name} = {n}: must be a finite number")),
                _ => None,
            }
        }
        Leaf::Array(n) => match shapes.iter().find(|s| matches(s.key, &e.path)) {
            Some(s) if s.len != n => at(format!("{name} must have exactly {} elements, has {n}", s.len)),
            _ => None,
        },
        Leaf::Table | Leaf::Other => None,
    }
}

/// The first entry, in document order, that breaks a rule: a number
/// outside the range of its key, a float that is not finite, an array of
/// the wrong length.
pub fn check(entries: &[Entry], ranges: &[Range], shapes: &[Shape]) -> Result<(), Violation> {
    let first =
        entries.iter().filter_map(|e| violation(e, ranges, shapes)).min_by_key(|v| v.offset.unwrap_or(usize::MAX));
    first.map_or(Ok(()), Err)
}

/// Offset of `path` in the text, or of its nearest ancestor that is
/// written there (a derived value: its table).
pub fn offset_of(entries: &[Entry], path: &str) -> Option<usize> {
    let mut p = path;
    loop {
        if let Some(o) = entries.iter().find(|e| e.path == p).and_then(|e| e.offset) {
            return Some(o);
        }
        p = &p[..p.rfind(['.', '['])?];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_match_any_index_or_one() {
        assert!(matches("road[].burckhardt[0]", "road[12].burckhardt[0]"));
        assert!(!matches("road[].burckhardt[0]", "road[1].burckhardt[1]"));
        assert!(matches("a[][]", "a[0][2]"));
        assert!(!matches("a[][]", "a[0]"));
        assert!(!matches("vehicle.mass_kg", "vehicle.mass_kgx"));
        assert!(matches("vehicle.mass_kg", "vehicle.mass_kg"));
    }

    #[test]
    fn ranges_show_their_ends() {
        assert_eq!(Range::above("c1", 0.0, 3.0, "").to_string(), "(0, 3]");
        assert_eq!(Range::closed("m", 500.0, 20000.0, "kg").to_string(), "[500, 20000] kg");
        assert!(!Range::closed("m", 0.0, 1.0, "").contains(f64::NAN));
        assert_eq!(Range::closed("r", 1e-6, 1e6, "").to_string(), "[1e-6, 1e6]");
        assert_eq!([number(1e300), number(2337.0), number(0.385), number(f64::NAN)], ["1e300", "2337", "0.385", "NaN"]);
    }

    #[test]
    fn entries_carry_their_offsets_in_multi_line_arrays() {
        let text = "[t]\na = [\n  [1.0,\n   2.0],\n]\nb = { c = nan }\n";
        let e = entries_of_text(text).unwrap();
        let line = |p: &str| line_of(text, offset_of(&e, p).unwrap());
        assert_eq!((line("t.a"), line("t.a[0]"), line("t.a[0][1]"), line("t.b.c")), (2, 3, 4, 6));
        let v = check(&e, &[], &[Shape { key: "t.a[]", len: 3 }]).unwrap_err();
        assert_eq!(v.path, "t.a[0]");
        let v = check(&e, &[], &[]).unwrap_err();
        assert_eq!((v.path.as_str(), line_of(text, v.offset.unwrap())), ("t.b.c", 6));
    }

    #[test]
    fn line_of_never_splits_a_character() {
        assert_eq!(line_of("é\nx", 1), 1);
        assert_eq!(line_of("é\nx", 100), 2);
    }
}
