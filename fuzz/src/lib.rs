//! The bodies of the libFuzzer targets (`fuzz_targets/*.rs`), one function
//! a target: each takes libFuzzer's bytes, feeds them to one parser or
//! decoder of abs-hil, and panics (a finding) when a property of
//! docs/reliability.md does not hold. The same properties run as property
//! tests in `tests/fuzz_*.rs` and friends on every `cargo test`.

use abs_hil::bus::Received;
use abs_hil::can::codec::{self, CodecError, Decoded};
use abs_hil::can::{e2e, CanFrame, E2eReceiver};
use abs_hil::config::{Config, ConfigError};
use abs_hil::input::InputError;
use abs_hil::log::asc::AscReader;
use abs_hil::log::blf::BlfReader;
use abs_hil::log::candump::CandumpReader;
use abs_hil::log::mf4::Mf4Reader;
use abs_hil::log::{LogError, LogFrame};
use abs_hil::node::{ControllerNode, Outbox, PlantNode};
use abs_hil::scenario::{Scenario, ScenarioError};
use abs_hil::time::Tick;
use embedded_can::{ExtendedId, Frame as _, Id, StandardId};
use std::io::Cursor;
use std::path::Path;
use std::sync::OnceLock;

/// Input files are at most this long here: the time bound of a parse is a
/// bound on its input, not a clock.
const MAX_TEXT: usize = 16 * 1024;

/// The protected identifiers and their E2E data IDs (dbc/abs_hil.dbc).
const PROTECTED: [(u16, u16); 4] = [(0x080, 4224), (0x100, 4352), (0x101, 4353), (0x102, 4354)];
/// Every identifier of the DBC.
const DBC_IDS: [u16; 8] = [0x080, 0x100, 0x101, 0x102, 0x200, 0x201, 0x300, 0x301];

/// Bytes taken one at a time; zeros once they run out.
struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn u8(&mut self) -> u8 {
        let Some((&b, rest)) = self.0.split_first() else { return 0 };
        self.0 = rest;
        b
    }
    fn take(&mut self, n: usize) -> &[u8] {
        let (a, b) = self.0.split_at(n.min(self.0.len()));
        self.0 = b;
        a
    }
    fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

fn std_id(id: u16) -> Id {
    Id::Standard(StandardId::new(id & 0x7FF).unwrap_or(StandardId::ZERO))
}

fn raw(id: Id) -> u32 {
    match id {
        Id::Standard(s) => u32::from(s.as_raw()),
        Id::Extended(e) => e.as_raw(),
    }
}

/// A frame from the bytes: on a DBC identifier or any, of any length up to
/// 8, and for a protected identifier with a valid CRC when asked.
fn frame(b: &mut Bytes) -> CanFrame {
    let how = b.u8();
    let id = match how & 3 {
        0 | 1 => std_id(DBC_IDS[usize::from(b.u8() % 8)]),
        2 => std_id(u16::from_le_bytes([b.u8(), b.u8()])),
        _ => Id::Extended(
            ExtendedId::new(u32::from_le_bytes([b.u8(), b.u8(), b.u8(), b.u8()]) & 0x1FFF_FFFF)
                .unwrap_or(ExtendedId::ZERO),
        ),
    };
    let len = usize::from(b.u8() % 9);
    let mut data = [0u8; 8];
    data[..len].copy_from_slice(
        &{
            let mut d = [0u8; 8];
            let src = b.take(len);
            d[..src.len()].copy_from_slice(src);
            d
        }[..len],
    );
    if how & 4 != 0 {
        if let Some(&(_, data_id)) = PROTECTED.iter().find(|(p, _)| u32::from(*p) == raw(id)) {
            if len >= 2 {
                data[1] = (data[1] & 0xF0) | (data[1] & 0x0F) % 15;
                data[0] = e2e::crc(data_id, &data[..len]);
            }
        }
    }
    CanFrame::from_parts(id, &data[..len]).unwrap_or_else(|| unreachable!("at most 8 bytes"))
}

fn finite_in(x: f64, lo: f64, hi: f64) -> bool {
    x.is_finite() && (lo..=hi).contains(&x)
}

/// Decoded values are finite; command duties within the 10-bit signal.
fn assert_sane(d: &Decoded) {
    let fin = |w: &[f64; 4]| w.iter().all(|x| x.is_finite());
    let ok = match d {
        Decoded::WheelSpeeds(m) => fin(&m.speed_radps.0),
        Decoded::EcbCurrents(m) => fin(&m.current_a.0),
        Decoded::Chassis(m) => m.long_accel_mps2.is_finite() && m.pedal.is_finite(),
        Decoded::Duty(m) => m.duty.0.iter().all(|&x| finite_in(x, 0.0, 1.023 + 1e-6)),
        Decoded::Status(m) => m.est_speed_mps.is_finite() && fin(&m.slip.0),
        Decoded::TorqueCmd(m) => fin(&m.torque_nm.0),
        Decoded::WheelTorques(m) => fin(&m.torque_nm.0),
        Decoded::Truth(m) => m.speed_mps.is_finite() && m.distance_m.is_finite() && m.time_s.is_finite(),
    };
    assert!(ok, "{d:?}");
}

/// `codec::decode`: the message, or the typed error that names the id.
pub fn decode(data: &[u8]) {
    let mut b = Bytes(data);
    let ext = b.u8() & 1 == 1;
    let id = if ext {
        Id::Extended(
            ExtendedId::new(u32::from_le_bytes([b.u8(), b.u8(), b.u8(), b.u8()]) & 0x1FFF_FFFF)
                .unwrap_or(ExtendedId::ZERO),
        )
    } else {
        std_id(u16::from_le_bytes([b.u8(), b.u8()]))
    };
    let payload = b.0;
    let Some(f) = CanFrame::from_parts(id, payload) else {
        assert!(payload.len() > 8);
        return;
    };
    let spec = if ext { None } else { abs_hil::can::message(raw(id)) };
    match (codec::decode(&f), spec) {
        (Ok(d), Some(m)) => {
            assert_eq!(usize::from(m.dlc), payload.len());
            assert_sane(&d);
        }
        (Err(CodecError::WrongLength { id: got, expected, received }), Some(m)) => {
            assert_eq!((got, expected, received), (m.id, usize::from(m.dlc), payload.len()));
        }
        (Err(CodecError::UnknownId { id: got }), None) => assert_eq!(got, raw(id)),
        (r, m) => panic!("{f:?}: {r:?} for {m:?}"),
    }
}

/// The E2E check: a verdict for any bytes; acceptance only with the right CRC.
pub fn e2e(data: &[u8]) {
    let mut b = Bytes(data);
    let data_id = u16::from_le_bytes([b.u8(), b.u8()]);
    let mut rx = E2eReceiver::new(data_id, b.u8() % 16);
    while !b.is_empty() {
        let n = usize::from(b.u8() % 66);
        let p = b.take(n).to_vec();
        if b.u8() & 1 == 1 {
            rx.resync();
        }
        if rx.check(&p).accepted() {
            assert!(p.len() >= 2 && p[0] == e2e::crc(data_id, &p) && p[1] & 0x0F <= e2e::COUNTER_MAX, "{p:?}");
        }
    }
}

/// Genuine plant traffic of a running wet-jennite stop, tick by tick.
fn traffic() -> &'static [Vec<CanFrame>] {
    static T: OnceLock<Vec<Vec<CanFrame>>> = OnceLock::new();
    T.get_or_init(|| {
        let cfg = Config::default();
        let Ok(sc) = Scenario::load("wet-jennite") else { unreachable!("a built-in scenario") };
        let mut plant = PlantNode::new(&cfg, &sc, 1);
        let mut out = Outbox::default();
        (0..2000)
            .map(|k| {
                plant.tick(Tick::at_1khz(k), &mut out);
                out.iter().copied().collect()
            })
            .collect()
    })
}

/// The controller's `on_frame` and tick, on genuine traffic that the bytes
/// edit (a frame inserted, mutated or dropped per tick): no panic, every
/// duty finite in 0..=1, the rest of its outputs finite.
pub fn controller(data: &[u8]) {
    let mut b = Bytes(data);
    let mut ctrl = ControllerNode::new(&Config::default());
    let mut out = Outbox::default();
    for (k, genuine) in traffic().iter().enumerate() {
        if b.is_empty() {
            break;
        }
        let now = Tick::at_1khz(k as u64);
        let mut frames = genuine.clone();
        let op = b.u8();
        match op >> 5 {
            0..=3 => {}
            4 | 5 => {
                let f = frame(&mut b);
                let at = usize::from(b.u8()) % (frames.len() + 1);
                frames.insert(at, f);
            }
            6 => {
                let i = usize::from(b.u8()) % frames.len().max(1);
                if let Some(f) = frames.get_mut(i) {
                    let mut d = f.data().to_vec();
                    let j = usize::from(b.u8());
                    let x = b.u8().max(1);
                    if !d.is_empty() {
                        let n = d.len();
                        d[j % n] ^= x;
                    }
                    *f = CanFrame::from_parts(f.id(), &d).unwrap_or(*f);
                }
            }
            _ => {
                let i = usize::from(b.u8()) % frames.len().max(1);
                if i < frames.len() {
                    frames.remove(i);
                }
            }
        }
        for f in frames {
            ctrl.on_frame(&Received { frame: f, timestamp: now.time() }, now);
        }
        ctrl.tick(now, &mut out);
        let l = &ctrl.last;
        assert!(l.duty.0.iter().all(|&d| finite_in(d, 0.0, 1.0)), "duty {:?}", l.duty);
        assert!(l.torque_cmd_nm.0.iter().chain(&l.current_ref_a.0).all(|x| x.is_finite()), "{l:?}");
        assert!(l.est_speed_mps.is_finite() && l.slip.0.iter().all(|x| x.is_finite()), "{l:?}");
        for f in out.iter() {
            match codec::decode(f) {
                Ok(Decoded::Duty(m)) => assert!(m.duty.0.iter().all(|&x| finite_in(x, 0.0, 1.0)), "{m:?}"),
                Ok(d) => assert_sane(&d),
                Err(e) => panic!("the controller sent {f:?}: {e}"),
            }
        }
    }
}

/// The plant's `on_frame` and tick with frames from the bytes (duties with
/// valid CRCs and any bits, forged status and torque frames): the duty it
/// applies stays in 0..=1, its physics finite, its frames decode.
pub fn plant(data: &[u8]) {
    static SC: OnceLock<Scenario> = OnceLock::new();
    let sc = SC.get_or_init(|| Scenario::load("wet-jennite").unwrap_or_else(|_| unreachable!("built-in")));
    let mut b = Bytes(data);
    let mut plant = PlantNode::new(&Config::default(), sc, 1);
    let mut out = Outbox::default();
    let mut k = 0u64;
    while !b.is_empty() && k < 5000 {
        let now = Tick::at_1khz(k);
        for _ in 0..b.u8() % 4 {
            let f = frame(&mut b);
            plant.on_frame(&Received { frame: f, timestamp: now.time() }, now);
        }
        plant.tick(now, &mut out);
        assert!(plant.telemetry.duty.0.iter().all(|&d| finite_in(d, 0.0, 1.0)), "{:?}", plant.telemetry.duty);
        let t = plant.truth();
        assert!(finite_in(t.speed_mps, 0.0, 100.0) && t.distance_m.is_finite(), "{t:?}");
        for f in out.iter() {
            match codec::decode(f) {
                Ok(d) => assert_sane(&d),
                Err(e) => panic!("the plant sent {f:?}: {e}"),
            }
        }
        k += 1 + u64::from(b.u8() % 8);
    }
}

fn text(data: &[u8]) -> Option<String> {
    (data.len() <= MAX_TEXT).then(|| String::from_utf8_lossy(data).into_owned())
}

/// The line an error names is a line of the text (or the one after it).
fn assert_line(line: usize, text: &str) {
    assert!(
        line >= 1 && line <= text.lines().count().max(1) + 1,
        "line {line} of a {}-line text",
        text.lines().count()
    );
}

/// `Config::parse`: a configuration in range, or an error at a line.
pub fn config(data: &[u8]) {
    let Some(t) = text(data) else { return };
    match Config::parse(&t, Path::new("fuzz.toml")) {
        Ok(cfg) => assert_eq!(cfg.validate(), Ok(()), "accepted out of range: {t}"),
        Err(ConfigError::Invalid { line, .. }) => assert_line(line, &t),
        Err(e) => panic!("{e}"),
    }
}

/// `Scenario::parse`: a scenario, or an error at a line.
pub fn scenario(data: &[u8]) {
    let Some(t) = text(data) else { return };
    match Scenario::parse(&t, Path::new("fuzz.toml")) {
        Ok(sc) => {
            assert!(sc.max_time_s.is_finite() && sc.max_time_s > 0.0, "{sc:?}");
            assert!(sc.initial_speed_mps.is_finite(), "{sc:?}");
            assert!((0..=40).all(|i| finite_in(sc.pedal.at(f64::from(i) * 0.25), 0.0, 1.0)), "{sc:?}");
        }
        Err(ScenarioError::File(InputError::Invalid { line, .. })) => assert_line(line, &t),
        Err(e) => panic!("{e}"),
    }
}

/// Every item of a reader; a reader must end within one item a byte.
fn drain(it: impl Iterator<Item = Result<LogFrame, LogError>>, len: usize) {
    let n = it.take(len + 2).count();
    assert!(n <= len + 1, "a reader of {len} bytes gave more than {} items", len + 1);
}

/// The candump -L and ASC readers.
pub fn text_logs(data: &[u8]) {
    drain(CandumpReader::new(data), data.len());
    drain(AscReader::new(data), data.len());
}

/// The BLF and MF4 readers.
pub fn binary_logs(data: &[u8]) {
    if let Ok(r) = BlfReader::new(Cursor::new(data)) {
        drain(r, data.len());
    }
    if let Ok(r) = Mf4Reader::new(Cursor::new(data)) {
        drain(r, data.len());
    }
}

/// The kernel's receive records: control messages and frame bytes.
pub fn kernel_rx(data: &[u8]) {
    let _ = abs_hil::linux_can_rx::parse_control(data);
    if let Some(f) = abs_hil::linux_can_rx::frame_from_bytes(data, std::time::Duration::ZERO) {
        assert!(f.len() <= 64);
    }
}
