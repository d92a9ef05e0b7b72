//! ASAM MDF 4.1 bus logging (`.mf4`): the `CAN_DataFrame` channel groups
//! that asammdf's `MDF.extract_bus_logging` decodes with a DBC and that
//! CANalyzer and other MDF tools show as a CAN trace.
//!
//! The writer streams: it writes all metadata blocks when created, then
//! appends fixed-size records to one open `DT` block, and `finish` patches
//! the DT length, the cycle counts and the start time in place. Until then
//! the file is marked unfinalized (`UnFinMF`, "update cycle counters" and
//! "update last DT length"), as the standard provides for loggers, so a file
//! cut short by a crash is still readable (by asammdf and by [`Mf4Reader`]).
//!
//! Layout: one data group with 1-byte record ids and four channel groups,
//! each flagged bus event + plain bus event, with a CAN bus source (SI):
//!
//! | id | group             | record (after the id)                            |
//! |----|-------------------|--------------------------------------------------|
//! | 1  | `CAN_DataFrame`   | `t` f64, BusChannel, ID, IDE, DLC, DataLength, Dir, EDL, BRS, ESI, 8 DataBytes |
//! | 2  | `CAN_DataFrame`   | the same with 64 DataBytes (CAN FD)              |
//! | 3  | `CAN_RemoteFrame` | `t`, BusChannel, ID, IDE, DLC, DataLength, Dir   |
//! | 4  | `CAN_ErrorFrame`  | `t`, BusChannel, ID, IDE, DLC, DataLength, Dir, 8 DataBytes |
//!
//! The members are children (`cn_composition`) of the byte-array channel
//! named after the group, at byte 8 of the record: BusChannel (u8, channel
//! index + 1), ID (29 bits) and IDE (bit 31) in a u32, DLC, DataLength, the
//! Dir/EDL/BRS/ESI bits, DataBytes. For error frames, ID carries the
//! SocketCAN error class bits and DataBytes the 8 detail bytes.
//!
//! `t` is in seconds since the header's start time: the first frame's time
//! when it is a Unix time (from 1990 on), else zero (a simulation's run
//! time), so that both round-trip to the nanosecond for logs shorter than
//! about 100 days.

use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::time::Duration;

use super::blf::{fused, read_full, Le};
use super::{FrameKind, LogError, LogFrame, LogWriter, FD_LENGTHS, MAX_DATA};

const ID_FINAL: &[u8; 8] = b"MDF     ";
const ID_UNFINISHED: &[u8; 8] = b"UnFinMF ";
const VERSION: u16 = 410;
const UNFIN_CG_COUNTER: u16 = 0x1;
const UNFIN_LAST_DT_LENGTH: u16 = 0x4;

const CG_BUS_EVENT: u16 = 1 << 1;
const CG_PLAIN_BUS_EVENT: u16 = 1 << 2;
const CN_BUS_EVENT: u32 = 1 << 10;
const SI_TYPE_BUS: u8 = 2;
const SI_BUS_CAN: u8 = 2;
const CN_FIXED: u8 = 0;
const CN_MASTER: u8 = 2;
const SYNC_TIME: u8 = 1;
const DT_UINT_LE: u8 = 0;
const DT_FLOAT_LE: u8 = 4;
const DT_BYTES: u8 = 10;

const BLOCK_HEADER: usize = 24;
/// Largest metadata block the reader accepts.
const MAX_META_BLOCK: u64 = 1 << 20;
/// Most blocks of one kind (data groups, channel groups, channels, data
/// blocks) the reader follows.
const MAX_BLOCKS: usize = 1 << 16;
/// Largest record the reader accepts.
const MAX_RECORD: u32 = 1 << 16;

/// Record ids of the four channel groups.
const REC_CLASSIC: u8 = 1;
const REC_FD: u8 = 2;
const REC_REMOTE: u8 = 3;
const REC_ERROR: u8 = 4;

/// Timestamps from 1990 on are taken as Unix times.
const UNIX_EPOCH_THRESHOLD: Duration = Duration::from_secs(631_152_000);

fn format_error(offset: u64, message: impl Into<String>) -> LogError {
    LogError::Format { offset, message: message.into() }
}

/// One member of a frame structure: name suffix, byte offset in the record,
/// bit offset, bit count, data type.
type Member = (&'static str, u32, u8, u32, u8);

const MEMBERS_HEAD: [Member; 6] = [
    ("BusChannel", 8, 0, 8, DT_UINT_LE),
    ("ID", 9, 0, 29, DT_UINT_LE),
    ("IDE", 12, 7, 1, DT_UINT_LE),
    ("DLC", 13, 0, 4, DT_UINT_LE),
    ("DataLength", 14, 0, 8, DT_UINT_LE),
    ("Dir", 15, 0, 1, DT_UINT_LE),
];
const MEMBERS_FD: [Member; 3] =
    [("EDL", 15, 1, 1, DT_UINT_LE), ("BRS", 15, 2, 1, DT_UINT_LE), ("ESI", 15, 3, 1, DT_UINT_LE)];

/// A channel group the writer lays out.
struct GroupSpec {
    record_id: u8,
    name: &'static str,
    fd_bits: bool,
    data_bytes: u32,
}

const GROUPS: [GroupSpec; 4] = [
    GroupSpec { record_id: REC_CLASSIC, name: "CAN_DataFrame", fd_bits: true, data_bytes: 8 },
    GroupSpec { record_id: REC_FD, name: "CAN_DataFrame", fd_bits: true, data_bytes: 64 },
    GroupSpec { record_id: REC_REMOTE, name: "CAN_RemoteFrame", fd_bits: false, data_bytes: 0 },
    GroupSpec { record_id: REC_ERROR, name: "CAN_ErrorFrame", fd_bits: false, data_bytes: 8 },
];

impl GroupSpec {
    fn record_size(&self) -> u32 {
        16 + self.data_bytes
    }
}

/// Metadata blocks laid out in memory before they are written.
struct Layout {
    buf: Vec<u8>,
    base: u64,
}

impl Layout {
    /// Appends a block; returns its file offset.
    fn add(&mut self, id: &[u8; 4], links: usize, data: &[u8]) -> u64 {
        let at = self.base + self.buf.len() as u64;
        let len = BLOCK_HEADER + 8 * links + data.len();
        self.buf.extend_from_slice(b"##");
        self.buf.extend_from_slice(&id[2..]);
        self.buf.extend_from_slice(&[0; 4]);
        self.buf.extend_from_slice(&(len as u64).to_le_bytes());
        self.buf.extend_from_slice(&(links as u64).to_le_bytes());
        self.buf.resize(self.buf.len() + 8 * links, 0);
        self.buf.extend_from_slice(data);
        self.buf.resize(self.buf.len().next_multiple_of(8), 0);
        at
    }

    /// Sets link `i` of the block at `block` to `target`.
    fn link(&mut self, block: u64, i: usize, target: u64) {
        let at = (block - self.base) as usize + BLOCK_HEADER + 8 * i;
        self.buf[at..at + 8].copy_from_slice(&target.to_le_bytes());
    }

    /// A `TX` block holding `text`.
    fn text(&mut self, id: &[u8; 4], text: &str) -> u64 {
        let mut data = text.as_bytes().to_vec();
        data.push(0);
        self.add(id, 0, &data)
    }

    /// A `CN` block; returns its offset.
    fn channel(
        &mut self,
        name: &str,
        (kind, sync, data_type, bit_offset, byte_offset, bits, flags): ChannelSpec,
    ) -> u64 {
        let tx = self.text(b"##TX", name);
        let mut d = [0u8; 72];
        d[0] = kind;
        d[1] = sync;
        d[2] = data_type;
        d[3] = bit_offset;
        d[4..8].copy_from_slice(&byte_offset.to_le_bytes());
        d[8..12].copy_from_slice(&bits.to_le_bytes());
        d[12..16].copy_from_slice(&flags.to_le_bytes());
        let cn = self.add(b"##CN", 8, &d);
        self.link(cn, 2, tx);
        cn
    }
}

/// cn_type, sync type, data type, bit offset, byte offset, bit count, flags.
type ChannelSpec = (u8, u8, u8, u8, u32, u32, u32);

/// Writes [`LogFrame`]s as an MDF 4.1 bus log, streaming fixed-size records
/// through a buffer; memory use does not grow with the log.
#[derive(Debug)]
pub struct Mf4Writer<W: Write + Seek> {
    out: BufWriter<W>,
    base: u64,
    hd_at: u64,
    dt_at: u64,
    /// File offsets of the four channel groups' cycle counters.
    counter_at: [u64; 4],
    counts: [u64; 4],
    data_len: u64,
    origin: Option<Duration>,
}

/// Writes one bus-event channel group (its CG, the master time channel, the
/// frame structure channel and its members); returns the CG's offset.
fn channel_group(l: &mut Layout, g: &GroupSpec, si: u64, unit: u64) -> u64 {
    let mut cg_data = [0u8; 32];
    cg_data[0..8].copy_from_slice(&u64::from(g.record_id).to_le_bytes());
    cg_data[16..18].copy_from_slice(&(CG_BUS_EVENT | CG_PLAIN_BUS_EVENT).to_le_bytes());
    cg_data[18..20].copy_from_slice(&u16::from(b'.').to_le_bytes());
    cg_data[24..28].copy_from_slice(&g.record_size().to_le_bytes());
    let cg = l.add(b"##CG", 6, &cg_data);
    let acq = l.text(b"##TX", g.name);
    l.link(cg, 2, acq);
    l.link(cg, 3, si);
    let t = l.channel("t", (CN_MASTER, SYNC_TIME, DT_FLOAT_LE, 0, 0, 64, 0));
    l.link(t, 6, unit);
    l.link(cg, 1, t);
    let frame_bits = (8 + g.data_bytes) * 8;
    let frame = l.channel(g.name, (CN_FIXED, 0, DT_BYTES, 0, 8, frame_bits, CN_BUS_EVENT));
    l.link(t, 0, frame);
    let mut members: Vec<Member> = MEMBERS_HEAD.to_vec();
    if g.fd_bits {
        members.extend_from_slice(&MEMBERS_FD);
    }
    if g.data_bytes > 0 {
        members.push(("DataBytes", 16, 0, g.data_bytes * 8, DT_BYTES));
    }
    let mut prev = None;
    for (suffix, byte, bit, bits, dtype) in members {
        let cn = l.channel(&format!("{}.{suffix}", g.name), (CN_FIXED, 0, dtype, bit, byte, bits, CN_BUS_EVENT));
        match prev {
            None => l.link(frame, 1, cn),
            Some(p) => l.link(p, 0, cn),
        }
        prev = Some(cn);
    }
    cg
}

impl<W: Write + Seek> Mf4Writer<W> {
    /// Writes the metadata blocks at the current position of `out` and opens
    /// the data block.
    pub fn new(mut out: W) -> Result<Self, LogError> {
        let base = out.stream_position()?;
        let mut l = Layout { buf: Vec::with_capacity(16 * 1024), base };
        l.buf.extend_from_slice(&id_block(false));
        let hd = l.add(b"##HD", 6, &[0; 32]);
        let fh_time = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
        let mut fh_data = [0u8; 16];
        fh_data[0..8].copy_from_slice(&u64::try_from(fh_time.as_nanos()).unwrap_or(0).to_le_bytes());
        let fh = l.add(b"##FH", 2, &fh_data);
        let fh_md = l.text(
            b"##MD",
            concat!(
                "<FHcomment><TX>bus log</TX><tool_id>abs-hil</tool_id><tool_vendor>abs-hil</tool_vendor>",
                "<tool_version>",
                env!("CARGO_PKG_VERSION"),
                "</tool_version></FHcomment>"
            ),
        );
        l.link(fh, 1, fh_md);
        l.link(hd, 1, fh);
        let dg = l.add(b"##DG", 4, &[1, 0, 0, 0, 0, 0, 0, 0]);
        l.link(hd, 0, dg);
        let si_name = l.text(b"##TX", "CAN");
        let si = l.add(b"##SI", 3, &[SI_TYPE_BUS, SI_BUS_CAN, 0, 0, 0, 0, 0, 0]);
        l.link(si, 0, si_name);
        l.link(si, 1, si_name);
        let unit = l.text(b"##TX", "s");
        let mut counter_at = [0u64; 4];
        let mut prev_cg = None;
        for (g, counter) in GROUPS.iter().zip(counter_at.iter_mut()) {
            let cg = channel_group(&mut l, g, si, unit);
            *counter = cg + BLOCK_HEADER as u64 + 6 * 8 + 8;
            match prev_cg {
                None => l.link(dg, 1, cg),
                Some(p) => l.link(p, 0, cg),
            }
            prev_cg = Some(cg);
        }
        let dt = l.add(b"##DT", 0, &[]);
        l.link(dg, 2, dt);
        out.write_all(&l.buf)?;
        Ok(Self {
            out: BufWriter::with_capacity(64 * 1024, out),
            base,
            hd_at: hd,
            dt_at: dt,
            counter_at,
            counts: [0; 4],
            data_len: 0,
            origin: None,
        })
    }

    /// Finishes the file and returns the output.
    pub fn into_inner(mut self) -> Result<W, LogError> {
        self.finish()?;
        self.out.into_inner().map_err(|e| LogError::Io(e.into_error()))
    }

    fn patch(&mut self, at: u64, bytes: &[u8]) -> Result<(), LogError> {
        self.out.seek(SeekFrom::Start(at))?;
        self.out.write_all(bytes)?;
        Ok(())
    }
}

/// The ID block, finalized or not.
fn id_block(finished: bool) -> [u8; 64] {
    let mut id = [0u8; 64];
    id[0..8].copy_from_slice(if finished { ID_FINAL } else { ID_UNFINISHED });
    id[8..16].copy_from_slice(b"4.10    ");
    id[16..24].copy_from_slice(b"abs-hil ");
    id[28..30].copy_from_slice(&VERSION.to_le_bytes());
    if !finished {
        id[60..62].copy_from_slice(&(UNFIN_CG_COUNTER | UNFIN_LAST_DT_LENGTH).to_le_bytes());
    }
    id
}

fn nanos(d: Duration) -> i128 {
    i128::try_from(d.as_nanos()).unwrap_or(i128::MAX)
}

impl<W: Write + Seek> LogWriter for Mf4Writer<W> {
    fn write(&mut self, f: &LogFrame) -> Result<(), LogError> {
        let origin =
            *self.origin.get_or_insert(if f.timestamp >= UNIX_EPOCH_THRESHOLD { f.timestamp } else { Duration::ZERO });
        let t = (nanos(f.timestamp) - nanos(origin)) as f64 / 1e9;
        let (rec, group) = match (f.kind, f.fd) {
            (FrameKind::Data, false) => (REC_CLASSIC, 0),
            (FrameKind::Data, true) => (REC_FD, 1),
            (FrameKind::Remote, _) => (REC_REMOTE, 2),
            (FrameKind::Error, _) => (REC_ERROR, 3),
        };
        let mut r = [0u8; 1 + 16 + MAX_DATA];
        r[0] = rec;
        r[1..9].copy_from_slice(&t.to_le_bytes());
        r[9] = f.channel.saturating_add(1);
        let id = (f.id & 0x1FFF_FFFF) | if f.extended && f.kind != FrameKind::Error { 1 << 31 } else { 0 };
        r[10..14].copy_from_slice(&id.to_le_bytes());
        let len = f.len();
        r[14] = if f.fd { FD_LENGTHS.iter().position(|&l| l >= len).unwrap_or(15) as u8 } else { len as u8 };
        r[15] = len as u8;
        r[16] = if f.fd { 0b10 | u8::from(f.brs) << 2 | u8::from(f.esi) << 3 } else { 0 };
        let data = f.data();
        r[17..17 + data.len()].copy_from_slice(data);
        let size = 1 + GROUPS[group].record_size() as usize;
        self.out.write_all(&r[..size])?;
        self.counts[group] += 1;
        self.data_len += size as u64;
        Ok(())
    }

    fn finish(&mut self) -> Result<(), LogError> {
        let end = self.out.stream_position()?;
        let dt_len = BLOCK_HEADER as u64 + self.data_len;
        self.patch(self.dt_at + 8, &dt_len.to_le_bytes())?;
        for (at, count) in self.counter_at.into_iter().zip(self.counts) {
            self.patch(at, &count.to_le_bytes())?;
        }
        let start = self.origin.map_or(0, |o| u64::try_from(o.as_nanos()).unwrap_or(u64::MAX));
        self.patch(self.hd_at + BLOCK_HEADER as u64 + 6 * 8, &start.to_le_bytes())?;
        self.patch(self.base, &id_block(true))?;
        self.out.seek(SeekFrom::Start(end))?;
        self.out.flush()?;
        Ok(())
    }
}

/// A block read from the file: its id, links and data.
struct Block {
    id: [u8; 4],
    links: Vec<u64>,
    data: Vec<u8>,
}

fn read_block<R: Read + Seek>(r: &mut R, at: u64, max_len: u64) -> Result<Block, LogError> {
    r.seek(SeekFrom::Start(at))?;
    let mut head = [0u8; BLOCK_HEADER];
    if read_full(r, &mut head)? < BLOCK_HEADER {
        return Err(format_error(at, "block header truncated"));
    }
    let le = Le::new(&head);
    let id = le.array::<4>(0).unwrap_or_default();
    if &id[..2] != b"##" {
        return Err(format_error(at, "no block signature"));
    }
    let len = le.u64(8).unwrap_or(0);
    let links = le.u64(16).unwrap_or(0);
    if len > max_len {
        return Err(format_error(at, format!("block of {len} bytes exceeds {max_len}")));
    }
    if len < BLOCK_HEADER as u64 {
        return Err(format_error(at, format!("block of {len} bytes is shorter than its {BLOCK_HEADER}-byte header")));
    }
    let link_bytes = links.checked_mul(8).filter(|&b| b <= len.saturating_sub(BLOCK_HEADER as u64));
    let Some(link_bytes) = link_bytes else {
        return Err(format_error(at, format!("{links} links do not fit a block of {len} bytes")));
    };
    let mut body = Vec::new();
    let want = len - BLOCK_HEADER as u64;
    r.take(want).read_to_end(&mut body)?;
    if (body.len() as u64) < want {
        return Err(format_error(at, "block truncated"));
    }
    let (link_part, data) = body.split_at(link_bytes as usize);
    let links = link_part.chunks_exact(8).map(|c| Le::new(c).u64(0).unwrap_or(0)).collect();
    Ok(Block { id, links, data: data.to_vec() })
}

fn expect(b: &Block, at: u64, id: &[u8; 4], links: usize) -> Result<(), LogError> {
    if &b.id != id {
        return Err(format_error(at, format!("expected a {} block", String::from_utf8_lossy(&id[2..]))));
    }
    if b.links.len() < links {
        return Err(format_error(
            at,
            format!("{} block with {} links", String::from_utf8_lossy(&id[2..]), b.links.len()),
        ));
    }
    Ok(())
}

fn link(b: &Block, i: usize) -> u64 {
    b.links.get(i).copied().unwrap_or(0)
}

fn read_text<R: Read + Seek>(r: &mut R, at: u64) -> Result<String, LogError> {
    if at == 0 {
        return Ok(String::new());
    }
    let b = read_block(r, at, MAX_META_BLOCK)?;
    if &b.id != b"##TX" && &b.id != b"##MD" {
        return Err(format_error(at, "expected a TX block"));
    }
    let end = b.data.iter().position(|&c| c == 0).unwrap_or(b.data.len());
    Ok(String::from_utf8_lossy(&b.data[..end]).into_owned())
}

/// Where an integer or byte field lies in a record.
#[derive(Debug, Clone, Copy)]
struct Field {
    byte: usize,
    bit: u32,
    bits: u32,
}

impl Field {
    fn uint(&self, rec: &[u8]) -> u64 {
        let mut v = [0u8; 8];
        let bytes = rec.get(self.byte..).unwrap_or(&[]);
        let n = bytes.len().min(8);
        v[..n].copy_from_slice(&bytes[..n]);
        // The bit offset is the file's: 64 or more shifts everything out.
        let v = u64::from_le_bytes(v).checked_shr(self.bit).unwrap_or(0);
        if self.bits >= 64 {
            v
        } else {
            v & ((1u64 << self.bits) - 1)
        }
    }

    fn bytes<'a>(&self, rec: &'a [u8]) -> &'a [u8] {
        rec.get(self.byte..self.byte + (self.bits / 8) as usize).unwrap_or(&[])
    }
}

/// What a channel group holds and how to decode its records.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Data,
    Remote,
    Error,
}

#[derive(Debug, Clone, Copy)]
struct Decoder {
    kind: Option<Kind>,
    size: usize,
    time: Option<(Field, u8)>,
    bus: Option<Field>,
    id: Option<Field>,
    ide: Option<Field>,
    dlc: Option<Field>,
    data_length: Option<Field>,
    edl: Option<Field>,
    brs: Option<Field>,
    esi: Option<Field>,
    data: Option<Field>,
}

/// A record source spanning the data blocks of one data group.
#[derive(Debug)]
struct Segments {
    /// (file offset of the payload, payload length), in order.
    list: Vec<(u64, u64)>,
    next: usize,
    left: u64,
}

/// The data group being read: its data blocks, record id size and the
/// decoders of its channel groups by record id.
#[derive(Debug)]
struct OpenGroup {
    segments: Segments,
    rec_id_size: u8,
    decoders: Vec<(u64, Decoder)>,
}

/// Reads the CAN frames of an MDF4 bus log: the `CAN_DataFrame`,
/// `CAN_RemoteFrame` and `CAN_ErrorFrame` groups of uncompressed data
/// groups (`DT` blocks or `DL` lists of them), in file order.
///
/// Metadata blocks, records and block counts are bounded; a foreign,
/// truncated or corrupt file yields one [`LogError::Format`] and then ends.
/// A file left unfinalized by a crashed writer is read up to its last
/// complete record.
#[derive(Debug)]
pub struct Mf4Reader<R: Read + Seek> {
    input: R,
    origin: Duration,
    /// Data groups not yet read.
    groups: Vec<u64>,
    unfinished: bool,
    file_len: u64,
    current: Option<OpenGroup>,
    pos: u64,
    record: Vec<u8>,
    done: bool,
}

impl<R: Read + Seek> Mf4Reader<R> {
    /// Reads the ID and header blocks and the list of data groups.
    pub fn new(mut input: R) -> Result<Self, LogError> {
        let file_len = input.seek(SeekFrom::End(0))?;
        input.seek(SeekFrom::Start(0))?;
        let mut id = [0u8; 64];
        let got = read_full(&mut input, &mut id)?;
        let unfinished = match id.get(..8) {
            Some(s) if s == ID_FINAL => false,
            Some(s) if s == ID_UNFINISHED => true,
            _ => return Err(format_error(0, "not an MDF file")),
        };
        if got < 64 {
            return Err(format_error(got as u64, "ID block truncated"));
        }
        let version = Le::new(&id).u16(28).unwrap_or(0);
        if version < 400 {
            return Err(format_error(28, format!("MDF version {version}: only MDF 4 is supported")));
        }
        let hd = read_block(&mut input, 64, MAX_META_BLOCK)?;
        expect(&hd, 64, b"##HD", 6)?;
        let start = Le::new(&hd.data).u64(0).ok_or_else(|| format_error(64, "HD block too short"))?;
        let mut groups = Vec::new();
        let mut dg = link(&hd, 0);
        while dg != 0 {
            if groups.len() >= MAX_BLOCKS || groups.contains(&dg) {
                return Err(format_error(dg, "data group list loops or is too long"));
            }
            groups.push(dg);
            let b = read_block(&mut input, dg, MAX_META_BLOCK)?;
            expect(&b, dg, b"##DG", 4)?;
            dg = link(&b, 0);
        }
        groups.reverse();
        Ok(Self {
            input,
            origin: Duration::from_nanos(start),
            groups,
            unfinished,
            file_len,
            current: None,
            pos: 0,
            record: Vec::new(),
            done: false,
        })
    }

    /// Whether the file was left unfinalized (a writer that did not finish).
    pub fn is_unfinished(&self) -> bool {
        self.unfinished
    }

    /// Channels of a channel group with their names, following compositions.
    fn channels(&mut self, first: u64) -> Result<Vec<(String, Block, u64)>, LogError> {
        let mut out = Vec::new();
        let mut stack = vec![first];
        while let Some(at) = stack.pop() {
            let mut cn = at;
            while cn != 0 {
                if out.len() >= MAX_BLOCKS || out.iter().any(|(_, _, a)| *a == cn) {
                    return Err(format_error(cn, "channel list loops or is too long"));
                }
                let b = read_block(&mut self.input, cn, MAX_META_BLOCK)?;
                expect(&b, cn, b"##CN", 8)?;
                let name = read_text(&mut self.input, link(&b, 2))?;
                let (next, composition) = (link(&b, 0), link(&b, 1));
                if composition != 0 {
                    stack.push(composition);
                }
                out.push((name, b, cn));
                cn = next;
            }
        }
        Ok(out)
    }

    fn decoder(&mut self, cg: &Block, at: u64) -> Result<Decoder, LogError> {
        let le = Le::new(&cg.data);
        let size = le.u32(24).ok_or_else(|| format_error(at, "CG block too short"))?;
        let inval = le.u32(28).unwrap_or(0);
        let flags = le.u16(16).unwrap_or(0);
        if flags & 1 != 0 {
            return Err(format_error(at, "variable-length (VLSD) channel groups are not supported"));
        }
        let total = size.checked_add(inval).filter(|&s| s <= MAX_RECORD);
        let total = total.ok_or_else(|| format_error(at, format!("record of {size} bytes exceeds {MAX_RECORD}")))?;
        let mut d = Decoder {
            kind: None,
            size: total as usize,
            time: None,
            bus: None,
            id: None,
            ide: None,
            dlc: None,
            data_length: None,
            edl: None,
            brs: None,
            esi: None,
            data: None,
        };
        for (name, cn, cn_at) in self.channels(link(cg, 1))? {
            let c = Le::new(&cn.data);
            let (Some(kind), Some(dtype), Some(bit), Some(byte), Some(bits)) =
                (c.u8(0), c.u8(2), c.u8(3), c.u32(4), c.u32(8))
            else {
                return Err(format_error(cn_at, "CN block too short"));
            };
            let field = Field { byte: byte as usize, bit: u32::from(bit), bits };
            let end = u64::from(byte) * 8 + u64::from(bit) + u64::from(bits);
            if end > u64::from(size) * 8 || (dtype != DT_BYTES && bits > 64) || bits == 0 {
                return Err(format_error(cn_at, format!("channel {name:?} lies outside its {size}-byte record")));
            }
            if kind == CN_MASTER {
                d.time = Some((field, dtype));
                continue;
            }
            let (group, member) = name.split_once('.').unwrap_or((name.as_str(), ""));
            let group_kind = match group {
                "CAN_DataFrame" => Kind::Data,
                "CAN_RemoteFrame" => Kind::Remote,
                "CAN_ErrorFrame" => Kind::Error,
                _ => continue,
            };
            d.kind = Some(group_kind);
            let slot = match member {
                "BusChannel" => &mut d.bus,
                "ID" => &mut d.id,
                "IDE" => &mut d.ide,
                "DLC" => &mut d.dlc,
                "DataLength" => &mut d.data_length,
                "EDL" => &mut d.edl,
                "BRS" => &mut d.brs,
                "ESI" => &mut d.esi,
                "DataBytes" if dtype == DT_BYTES => &mut d.data,
                _ => continue,
            };
            *slot = Some(field);
        }
        if d.kind.is_some() {
            match d.time {
                Some((f, DT_FLOAT_LE)) if f.bits == 64 || f.bits == 32 => {}
                _ => return Err(format_error(at, "bus log group without a float time master channel")),
            }
            if d.id.is_none() || (d.kind != Some(Kind::Remote) && d.data.is_none()) {
                return Err(format_error(at, "bus log group without ID or DataBytes"));
            }
        }
        Ok(d)
    }

    /// The data blocks of a data group.
    fn segments(&mut self, first: u64) -> Result<Segments, LogError> {
        let mut list = Vec::new();
        let mut pending = vec![first];
        let mut lists = 0usize;
        while let Some(at) = pending.pop() {
            if at == 0 {
                continue;
            }
            self.input.seek(SeekFrom::Start(at))?;
            let mut head = [0u8; BLOCK_HEADER];
            if read_full(&mut self.input, &mut head)? < BLOCK_HEADER {
                return Err(format_error(at, "data block header truncated"));
            }
            let le = Le::new(&head);
            let len = le.u64(8).unwrap_or(0);
            match &head[..4] {
                b"##DT" => {
                    if list.len() >= MAX_BLOCKS * 16 {
                        return Err(format_error(at, "too many data blocks"));
                    }
                    let payload = at + BLOCK_HEADER as u64;
                    let mut n = len.saturating_sub(BLOCK_HEADER as u64);
                    if self.unfinished && n == 0 {
                        // An unfinalized file's last DT has no length yet.
                        n = self.file_len.saturating_sub(payload);
                    } else if payload.saturating_add(n) > self.file_len {
                        return Err(format_error(at, format!("data block of {len} bytes truncated")));
                    }
                    list.push((payload, n));
                }
                b"##DL" => {
                    lists += 1;
                    if lists > MAX_BLOCKS {
                        return Err(format_error(at, "too many data lists"));
                    }
                    let dl = read_block(&mut self.input, at, MAX_META_BLOCK)?;
                    expect(&dl, at, b"##DL", 1)?;
                    // Depth first, in order: next list last.
                    pending.push(link(&dl, 0));
                    pending.extend(dl.links.iter().skip(1).rev());
                }
                b"##DZ" => return Err(format_error(at, "compressed data blocks (DZ) are not supported")),
                _ => return Err(format_error(at, "expected a DT or DL block")),
            }
        }
        Ok(Segments { list, next: 0, left: 0 })
    }

    /// Opens the next data group; `false` when there is none.
    fn open_group(&mut self) -> Result<bool, LogError> {
        let Some(dg_at) = self.groups.pop() else { return Ok(false) };
        let dg = read_block(&mut self.input, dg_at, MAX_META_BLOCK)?;
        expect(&dg, dg_at, b"##DG", 4)?;
        let rec_id_size = dg.data.first().copied().unwrap_or(0);
        if ![0, 1, 2, 4, 8].contains(&rec_id_size) {
            return Err(format_error(dg_at, format!("record id size {rec_id_size}")));
        }
        let mut decoders = Vec::new();
        let mut cg_at = link(&dg, 1);
        while cg_at != 0 {
            if decoders.len() >= MAX_BLOCKS {
                return Err(format_error(cg_at, "too many channel groups"));
            }
            let cg = read_block(&mut self.input, cg_at, MAX_META_BLOCK)?;
            expect(&cg, cg_at, b"##CG", 6)?;
            let record_id = Le::new(&cg.data).u64(0).unwrap_or(0);
            decoders.push((record_id, self.decoder(&cg, cg_at)?));
            if decoders.iter().filter(|(r, _)| *r == record_id).count() > 1 {
                return Err(format_error(cg_at, format!("record id {record_id} used twice")));
            }
            cg_at = link(&cg, 0);
        }
        if rec_id_size == 0 && decoders.len() > 1 {
            return Err(format_error(dg_at, "several channel groups without record ids"));
        }
        let segments = self.segments(link(&dg, 2))?;
        self.current = Some(OpenGroup { segments, rec_id_size, decoders });
        Ok(true)
    }

    /// Reads exactly `buf.len()` bytes across data blocks; the count read.
    fn read_records(&mut self, buf_len: usize) -> Result<usize, LogError> {
        let Some(OpenGroup { segments: seg, .. }) = self.current.as_mut() else { return Ok(0) };
        self.record.resize(buf_len, 0);
        let mut got = 0;
        while got < buf_len {
            if seg.left == 0 {
                let Some(&(at, len)) = seg.list.get(seg.next) else { break };
                seg.next += 1;
                self.input.seek(SeekFrom::Start(at))?;
                self.pos = at;
                seg.left = len;
                continue;
            }
            let want = (buf_len - got).min(usize::try_from(seg.left).unwrap_or(usize::MAX));
            let n = read_full(&mut self.input, &mut self.record[got..got + want])?;
            if n == 0 {
                seg.left = 0;
                continue;
            }
            got += n;
            seg.left -= n as u64;
            self.pos += n as u64;
        }
        Ok(got)
    }

    fn step(&mut self) -> Result<Option<LogFrame>, LogError> {
        loop {
            let Some(OpenGroup { rec_id_size, .. }) = &self.current else {
                if !self.open_group()? {
                    return Ok(None);
                }
                continue;
            };
            let id_len = usize::from(*rec_id_size);
            let at = self.pos;
            let got = self.read_records(id_len)?;
            let mut id_bytes = [0u8; 8];
            let n = got.min(8);
            id_bytes[..n].copy_from_slice(&self.record[..n]);
            let record_id = u64::from_le_bytes(id_bytes);
            if id_len > 0 && got == 0 {
                self.current = None;
                continue;
            }
            if got < id_len {
                return Err(format_error(at, "record id truncated"));
            }
            let Some(OpenGroup { decoders, .. }) = &self.current else { continue };
            let Some(d) = decoders.iter().find(|(r, _)| id_len == 0 || *r == record_id).map(|(_, d)| *d) else {
                return Err(format_error(at, format!("unknown record id {record_id}")));
            };
            let got = self.read_records(d.size)?;
            if id_len == 0 && got == 0 {
                self.current = None;
                continue;
            }
            if got < d.size {
                if self.unfinished {
                    return Ok(None); // a crashed writer's last, partial record
                }
                return Err(format_error(at, "record truncated"));
            }
            if d.kind.is_some() {
                return self.decode(&d, at).map(Some);
            }
        }
    }

    fn decode(&self, d: &Decoder, at: u64) -> Result<LogFrame, LogError> {
        let rec = &self.record[..];
        let get = |f: Option<Field>| f.map(|f| f.uint(rec));
        let t = match d.time {
            Some((f, _)) if f.bits == 32 => f64::from(f32::from_bits(f.uint(rec) as u32)),
            Some((f, _)) => f64::from_bits(f.uint(rec)),
            None => 0.0,
        };
        let t_ns = (t * 1e9).round();
        // `as` saturates a huge time to i128::MAX: the sum is checked.
        let ts = nanos(self.origin).checked_add(t_ns as i128).filter(|_| t_ns.is_finite());
        let Some(ts) = ts.and_then(|ts| u64::try_from(ts).ok()) else {
            return Err(format_error(at, format!("time {t} s out of range")));
        };
        let ts = Duration::from_nanos(ts);
        let channel = get(d.bus).map_or(0, |b| u8::try_from(b.saturating_sub(1)).unwrap_or(u8::MAX));
        let raw = get(d.id).unwrap_or(0) as u32;
        let ext = get(d.ide).map_or(raw & 0x8000_0000 != 0, |v| v != 0);
        let id = raw & 0x1FFF_FFFF;
        let dlc = get(d.dlc).unwrap_or(0) as usize;
        let bytes = d.data.map_or(&[][..], |f| f.bytes(rec));
        let frame = match d.kind {
            Some(Kind::Remote) => {
                let n = get(d.data_length).map_or(dlc, |v| v as usize).min(8);
                LogFrame::remote_frame(ts, id, ext, n as u8)
            }
            Some(Kind::Error) => {
                let mut detail = [0u8; 8];
                let n = bytes.len().min(8);
                detail[..n].copy_from_slice(&bytes[..n]);
                Ok(LogFrame::error_frame(ts, raw & 0x1FFF_FFFF, detail))
            }
            _ => {
                let edl = get(d.edl).unwrap_or(0) != 0;
                let len = get(d.data_length).map_or_else(
                    || if edl { FD_LENGTHS.get(dlc & 0xF).copied().unwrap_or(64) } else { dlc.min(8) },
                    |v| v as usize,
                );
                let payload =
                    bytes.get(..len).ok_or_else(|| format_error(at, format!("data length {len} exceeds DataBytes")))?;
                if edl {
                    LogFrame::fd_frame(ts, id, ext, payload, get(d.brs) == Some(1), get(d.esi) == Some(1))
                } else {
                    LogFrame::data_frame(ts, id, ext, payload)
                }
            }
        };
        frame.map(|f| f.with_channel(channel)).map_err(|e| format_error(at, e.to_string()))
    }
}

impl<R: Read + Seek> Iterator for Mf4Reader<R> {
    type Item = Result<LogFrame, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let step = self.step();
        fused(&mut self.done, step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    fn frames() -> Vec<LogFrame> {
        let t = Duration::from_secs(1_700_000_000);
        vec![
            LogFrame::data_frame(t, 0x100, false, &[1, 2, 3, 4, 5, 6, 7, 8]).unwrap(),
            LogFrame::fd_frame(t + Duration::from_millis(1), 0x1234_5678, true, &[9; 64], true, false).unwrap(),
            LogFrame::remote_frame(t + Duration::from_millis(2), 0x200, false, 4).unwrap(),
            LogFrame::error_frame(t + Duration::from_millis(3), 0x4, [1; 8]),
        ]
    }

    #[test]
    fn blocks_sizes_counts_and_records_are_as_laid_out() {
        let mut w = Mf4Writer::new(Cursor::new(Vec::new())).unwrap();
        frames().iter().for_each(|f| w.write(f).unwrap());
        let unfinished = w.out.get_ref().get_ref().clone();
        assert_eq!(&unfinished[..8], b"UnFinMF ");
        assert_eq!(Le::new(&unfinished).u16(60), Some(UNFIN_CG_COUNTER | UNFIN_LAST_DT_LENGTH));
        let (dt, counters) = (w.dt_at as usize, w.counter_at);
        let bytes = w.into_inner().unwrap().into_inner();
        let le = Le::new(&bytes);
        assert_eq!(
            (&bytes[..8], &bytes[8..12], le.u16(28), le.u16(60)),
            (&b"MDF     "[..], &b"4.10"[..], Some(410), Some(0))
        );
        assert_eq!(&bytes[64..68], b"##HD");
        assert_eq!(le.u64(64 + 24 + 48), Some(1_700_000_000_000_000_000), "HD start time");
        assert_eq!(&bytes[dt..dt + 4], b"##DT");
        let records = 25 + 81 + 17 + 25;
        assert_eq!(le.u64(dt + 8), Some(24 + records as u64));
        assert_eq!(bytes.len(), dt + 24 + records);
        for at in counters {
            assert_eq!(le.u64(at as usize), Some(1), "one frame per group");
            assert_eq!(&bytes[at as usize - 80..at as usize - 76], b"##CG");
        }
        let r = &bytes[dt + 24..];
        assert_eq!((r[0], f64::from_le_bytes(r[1..9].try_into().unwrap()), r[9]), (REC_CLASSIC, 0.0, 1));
        assert_eq!((Le::new(r).u32(10), r[14], r[15], &r[17..25]), (Some(0x100), 8, 8, &[1, 2, 3, 4, 5, 6, 7, 8][..]));
        let fd = &r[25..];
        assert_eq!((fd[0], Le::new(fd).u32(10), fd[14], fd[15], fd[16]), (REC_FD, Some(0x9234_5678), 15, 64, 0b0110));
        assert_eq!(f64::from_le_bytes(fd[1..9].try_into().unwrap()), 0.001);
        assert_eq!((r[25 + 81], r[25 + 81 + 17]), (REC_REMOTE, REC_ERROR));
        let back: Vec<_> = Mf4Reader::new(Cursor::new(bytes)).unwrap().map(Result::unwrap).collect();
        assert_eq!(back, frames());
    }

    #[test]
    fn oversized_blocks_and_link_loops_are_format_errors() {
        let bytes = Mf4Writer::new(Cursor::new(Vec::new())).unwrap().into_inner().unwrap().into_inner();
        let mut huge = bytes.clone();
        huge[64 + 8..64 + 16].copy_from_slice(&u64::MAX.to_le_bytes());
        assert!(matches!(Mf4Reader::new(Cursor::new(huge)), Err(LogError::Format { offset: 64, .. })));
        // The data group pointing to itself.
        let mut looped = bytes.clone();
        let dg = Le::new(&bytes).u64(64 + 24).unwrap();
        looped[dg as usize + 24..dg as usize + 32].copy_from_slice(&dg.to_le_bytes());
        assert!(matches!(Mf4Reader::new(Cursor::new(looped)), Err(LogError::Format { .. })));
        assert_eq!(Mf4Reader::new(Cursor::new(bytes)).unwrap().count(), 0);
        assert!(matches!(Mf4Reader::new(Cursor::new(b"MDF     ")), Err(LogError::Format { offset: 8, .. })));
    }
}
