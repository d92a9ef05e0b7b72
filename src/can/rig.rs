//! Rig profiles, compiled: a rig's own DBC plus a mapping of the signals the
//! nodes exchange onto its messages, compiled once into a [`Rig`] that
//! encodes and decodes frames with no parsing and no allocation.
//!
//! The built-in profile is our own DBC (`dbc/abs_hil.dbc`) mapped onto
//! itself: [`Rig::builtin`]. A rig's is a TOML file (`crate::rig::profile`
//! reads it), named by `--rig FILE`. docs/can.md lists the signals, marked
//! required or optional.
//!
//! Each group of signals ([`Group`]: the wheel speeds, the currents, the
//! chassis sensors, the duty, ...) is carried by one message of the rig, and
//! a message carries one group: a rig that splits the four wheel speeds over
//! two frames is refused with an error saying so.

pub use super::signals::{Group, Quantity, Sig, SigInfo, Values, N_SIGNALS, SIGNALS};
use super::units;
use crate::can::codec::{
    ChassisMsg, Decoded, DutyMsg, EcbCurrentsMsg, Faults, NodeState, StatusMsg, TorqueCmdMsg, TruthMsg, WheelSpeedsMsg,
    WheelTorquesMsg,
};
use crate::can::e2e::{self, E2eSender};
use crate::can::plan::{MessagePlan, Plan, SignalPlan, MAX_PAYLOAD};
use crate::can::{CanFrame, CodecError};
use crate::wheel::Wheels;
use embedded_can::{ExtendedId, Frame, Id, StandardId};
use std::path::PathBuf;

/// A profile that cannot be used: the file, the key and the problem.
#[derive(Debug, thiserror::Error)]
pub enum RigError {
    /// The profile or its DBC could not be read, or is not TOML.
    #[error(transparent)]
    Input(#[from] crate::input::InputError),
    /// The DBC does not compile into a packing plan.
    #[error(transparent)]
    Dbc(#[from] crate::can::plan::PlanError),
    /// A key of the profile is wrong.
    #[error("{path}:{line}: {key}: {problem}")]
    Profile {
        /// The profile file.
        path: PathBuf,
        /// 1-based line of the key (0 when the key is missing altogether).
        line: usize,
        /// The key, e.g. `signals.wheel_speed_fl`.
        key: String,
        /// What is wrong.
        problem: String,
    },
}

impl RigError {
    /// Bad input: exit code 2.
    pub fn exit_code(&self) -> u8 {
        2
    }
}

/// E2E protection of one message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum E2eProfile {
    /// An alive counter only.
    Counter,
    /// CRC-8-SAE-J1850 over the data ID (low, high byte) and every payload
    /// byte but the CRC's, with an alive counter (AUTOSAR E2E Profile 1
    /// style, as our own frames).
    Crc8J1850,
}

/// E2E fields of one message: signal indices in its [`MessagePlan`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct E2ePlan {
    /// The profile.
    pub profile: E2eProfile,
    /// The CRC signal (8 bits on a byte boundary), for [`E2eProfile::Crc8J1850`].
    pub crc: Option<usize>,
    /// Byte of the payload that holds the CRC.
    pub crc_byte: usize,
    /// The alive counter signal.
    pub counter: usize,
    /// Largest counter value; it wraps to 0 after it.
    pub counter_max: u8,
    /// Data ID the CRC covers (never sent).
    pub data_id: u16,
}

/// Where one signal goes: a message, a signal of it, and the factor from
/// the DBC's unit to ours.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Route {
    /// Message index in the plan.
    pub msg: usize,
    /// Signal index in the message.
    pub sig: usize,
    /// Internal value = DBC value * this.
    pub to_internal: f64,
}

/// A compiled profile.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    /// The profile file, or `built-in`.
    pub name: String,
    /// The DBC, compiled.
    pub plan: Plan,
    /// Bit rate of the bus, for bus-load figures.
    pub bitrate_bps: u32,
    /// Bit rate of the CAN FD data phase (frames with the bit-rate switch),
    /// for bus-load figures.
    pub data_bitrate_bps: u32,
    routes: [Option<Route>; N_SIGNALS],
    group_msg: [Option<usize>; Group::ALL.len()],
    fields: [Vec<Field>; Group::ALL.len()],
    msg_group: Vec<Option<Group>>,
    e2e: Vec<Option<E2ePlan>>,
    cycle_ms: Vec<u32>,
}

fn group_index(g: Group) -> usize {
    g as usize
}

/// The range of [`SIGNALS`] a group's signals occupy, worked out at
/// compile time.
fn group_signals(g: Group) -> std::ops::Range<usize> {
    const RANGES: [std::ops::Range<usize>; Group::ALL.len()] = [
        Group::ALL[0].signals(),
        Group::ALL[1].signals(),
        Group::ALL[2].signals(),
        Group::ALL[3].signals(),
        Group::ALL[4].signals(),
        Group::ALL[5].signals(),
        Group::ALL[6].signals(),
        Group::ALL[7].signals(),
    ];
    RANGES[g as usize].clone()
}

/// One mapped signal of a group, with what encoding and decoding need.
#[derive(Debug, Clone, PartialEq)]
struct Field {
    /// Index of the signal within its group (see [`Rig::encode_group`]).
    value: usize,
    /// The DBC signal.
    plan: SignalPlan,
    /// The multiplexor switch of its message, when the signal is multiplexed.
    switch: Option<crate::can::plan::Layout>,
    /// Internal value = DBC value * this.
    to_internal: f64,
    /// Its inverse.
    from_internal: f64,
}

/// The inputs of [`Rig::compile`]: what a profile file says, checked for
/// syntax but not yet against the DBC.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mapping {
    /// Signal maps.
    pub signals: Vec<SignalMap>,
    /// E2E settings per message.
    pub e2e: Vec<E2eMap>,
    /// Cycle-time overrides per message name, in ms, with their lines.
    pub cycle_ms: Vec<(String, u32, usize)>,
    /// Bus bit rate.
    pub bitrate_bps: u32,
    /// CAN FD data-phase bit rate.
    pub data_bitrate_bps: u32,
}

/// One `[signals]` entry.
#[derive(Debug, Clone, PartialEq)]
pub struct SignalMap {
    /// Index into [`SIGNALS`].
    pub sig: usize,
    /// DBC message name.
    pub message: String,
    /// DBC signal name.
    pub signal: String,
    /// Unit the DBC value is in; the DBC's own unit string when absent.
    pub unit: Option<String>,
    /// Line in the profile.
    pub line: usize,
}

/// One `[e2e.MESSAGE]` entry.
#[derive(Debug, Clone, PartialEq)]
pub struct E2eMap {
    /// DBC message name.
    pub message: String,
    /// `None` for `profile = "none"`.
    pub profile: Option<E2eProfile>,
    /// CRC signal name.
    pub crc: Option<String>,
    /// Counter signal name.
    pub counter: Option<String>,
    /// Data ID.
    pub data_id: u16,
    /// Line in the profile.
    pub line: usize,
}

/// Bus bit rate of the built-in profile.
pub const BUILTIN_BITRATE_BPS: u32 = 1_000_000;

impl Rig {
    /// The built-in profile: our own DBC onto itself.
    pub fn builtin() -> &'static Rig {
        static BUILTIN: std::sync::OnceLock<Rig> = std::sync::OnceLock::new();
        BUILTIN.get_or_init(|| {
            // The DBC is compiled into the binary and `builtin_compiles`
            // (below) compiles this same mapping in every test run: a DBC
            // edit that broke it fails the suite before it ships.
            #[allow(clippy::expect_used)]
            Self::try_builtin().expect("dbc/abs_hil.dbc compiles into the built-in profile")
        })
    }

    /// The built-in profile, or why our own DBC does not compile into it.
    pub fn try_builtin() -> Result<Rig, RigError> {
        Self::builtin_with_cycles(&[])
    }

    /// The built-in profile with some messages' cycle times overridden
    /// (message name, ms): our frames at a rig's rates (`compare --set
    /// sensor-cycles`).
    pub fn builtin_with_cycles(cycles_ms: &[(&str, u32)]) -> Result<Rig, RigError> {
        let plan = Plan::from_dbc(include_str!("../../dbc/abs_hil.dbc"), "dbc/abs_hil.dbc")?;
        let signals = SIGNALS
            .iter()
            .enumerate()
            .map(|(sig, s)| SignalMap {
                sig,
                message: s.builtin.0.into(),
                signal: s.builtin.1.into(),
                unit: None,
                line: 0,
            })
            .collect();
        let e2e = crate::can::scaling::MESSAGES
            .iter()
            .filter_map(|m| {
                m.e2e_data_id.map(|data_id| E2eMap {
                    message: m.name.into(),
                    profile: Some(E2eProfile::Crc8J1850),
                    crc: Some("Crc".into()),
                    counter: Some("AliveCounter".into()),
                    data_id,
                    line: 0,
                })
            })
            .collect();
        let cycle_ms = cycles_ms.iter().map(|(m, ms)| ((*m).to_string(), *ms, 0)).collect();
        let mapping =
            Mapping { signals, e2e, cycle_ms, bitrate_bps: BUILTIN_BITRATE_BPS, data_bitrate_bps: BUILTIN_BITRATE_BPS };
        // The built-in wheel radius does not matter: our DBC carries rad/s.
        Self::compile(plan, &mapping, 0.5, "built-in".as_ref())
    }

    /// Compiles a mapping against a plan. `wheel_radius_m` converts wheel
    /// surface speeds (km/h, m/s) to angular speed; `path` names the profile
    /// in errors.
    pub fn compile(
        plan: Plan,
        mapping: &Mapping,
        wheel_radius_m: f64,
        path: &std::path::Path,
    ) -> Result<Rig, RigError> {
        let err = |line: usize, key: String, problem: String| RigError::Profile {
            path: path.to_path_buf(),
            line,
            key,
            problem,
        };
        let n = plan.messages.len();
        let mut routing =
            Routing { routes: [None; N_SIGNALS], group_msg: [None; Group::ALL.len()], msg_group: vec![None; n] };
        for m in &mapping.signals {
            routing
                .add(&plan, m, wheel_radius_m)
                .map_err(|p| err(m.line, format!("signals.{}", SIGNALS[m.sig].key), p))?;
        }
        let Routing { routes, group_msg, msg_group } = routing;
        if let Some(missing) = SIGNALS.iter().enumerate().find(|(i, s)| s.required && routes[*i].is_none()) {
            return Err(err(0, format!("signals.{}", missing.1.key), "required, and not mapped".into()));
        }
        let mut e2e = vec![None; n];
        for e in &mapping.e2e {
            let key = format!("e2e.{}", e.message);
            let (mi, msg) = plan.message(&e.message).ok_or_else(|| {
                err(e.line, key.clone(), format!("message \"{}\" is not in {}", e.message, plan.source_name))
            })?;
            if msg_group[mi].is_none() {
                return Err(err(e.line, key, "no mapped signal is in this message".into()));
            }
            e2e[mi] = e2e_plan(msg, e, &routes, mi).map_err(|(k, p)| err(e.line, format!("{key}.{k}"), p))?;
        }
        let mut cycle_ms: Vec<u32> = plan.messages.iter().map(|m| m.cycle_ms.unwrap_or(0)).collect();
        for (name, ms, line) in &mapping.cycle_ms {
            let key = format!("cycle_ms.{name}");
            let (mi, _) = plan
                .message(name)
                .ok_or_else(|| err(*line, key.clone(), format!("message \"{name}\" is not in {}", plan.source_name)))?;
            cycle_ms[mi] = *ms;
        }
        for (mi, g) in msg_group.iter().enumerate() {
            if g.is_some() && cycle_ms[mi] == 0 {
                let m = &plan.messages[mi];
                return Err(err(
                    0,
                    format!("cycle_ms.{}", m.name),
                    format!("message {} has no GenMsgCycleTime in the DBC: give its cycle time in ms", m.name),
                ));
            }
        }
        let fields = Group::ALL.map(|g| fields_of(&plan, &routes, g));
        Ok(Rig {
            name: path.display().to_string(),
            fields,
            plan,
            bitrate_bps: mapping.bitrate_bps,
            data_bitrate_bps: mapping.data_bitrate_bps,
            routes,
            group_msg,
            msg_group,
            e2e,
            cycle_ms,
        })
    }

    /// Where a signal goes, when mapped.
    pub fn route(&self, s: Sig) -> Option<Route> {
        self.routes[s as usize]
    }

    /// The message that carries a group, when mapped.
    pub fn message_of(&self, g: Group) -> Option<&MessagePlan> {
        self.group_msg[group_index(g)].map(|i| &self.plan.messages[i])
    }

    /// The group a message carries.
    pub fn group_of(&self, msg: usize) -> Option<Group> {
        self.msg_group.get(msg).copied().flatten()
    }

    /// E2E fields of a message.
    pub fn e2e(&self, msg: usize) -> Option<&E2ePlan> {
        self.e2e.get(msg).and_then(|e| e.as_ref())
    }

    /// The receive-side layout of a message's E2E fields, with its data ID.
    pub fn e2e_layout(&self, msg: usize) -> Option<(u16, e2e::E2eLayout)> {
        let e = self.e2e(msg)?;
        let counter = self.plan.messages.get(msg)?.signals.get(e.counter)?.layout;
        let crc_byte = e.crc.map(|_| e.crc_byte);
        Some((e.data_id, e2e::E2eLayout { crc_byte, counter, counter_max: e.counter_max }))
    }

    /// The alive counter of a protected frame of this profile.
    pub fn counter_of(&self, frame: &CanFrame) -> Option<u8> {
        let mi = self.plan.index_of(frame.raw_id(), frame.is_extended())?;
        let (_, l) = self.e2e_layout(mi)?;
        // A counter is at most 8 bits (`compile` checks it).
        Some(l.counter.get_bits(frame.data()) as u8)
    }

    /// A protected frame of this profile with its alive counter set to `c`
    /// and its CRC (if any) recomputed: what a sender stuck on one counter
    /// sends. `None` for a frame this profile does not protect.
    pub fn with_counter(&self, frame: &CanFrame, c: u8) -> Option<CanFrame> {
        let mi = self.plan.index_of(frame.raw_id(), frame.is_extended())?;
        let (data_id, l) = self.e2e_layout(mi)?;
        let mut buf = [0u8; MAX_PAYLOAD];
        let n = frame.data().len();
        let bytes = buf.get_mut(..n)?;
        bytes.copy_from_slice(frame.data());
        l.counter.put_bits(bytes, u64::from(c.min(l.counter_max)));
        if let Some(b) = l.crc_byte.filter(|b| *b < n) {
            bytes[b] = e2e::crc_except(data_id, bytes, b);
        }
        if frame.is_fd() {
            CanFrame::fd(frame.id(), bytes, frame.is_brs())
        } else {
            CanFrame::new(frame.id(), bytes)
        }
    }

    /// Whether any message the nodes exchange is a CAN FD frame.
    pub fn uses_fd(&self) -> bool {
        self.group_msg.iter().flatten().any(|&mi| self.plan.messages.get(mi).is_some_and(|m| m.fd))
    }

    /// The message index of a group, when mapped.
    pub fn msg_of(&self, g: Group) -> Option<usize> {
        self.group_msg[group_index(g)]
    }

    /// Cycle time of a group's message (the profile's override or the
    /// DBC's); `None` when the group is not mapped.
    pub fn cycle_of(&self, g: Group) -> Option<std::time::Duration> {
        let ms = self.cycle_ms(self.msg_of(g)?);
        Some(std::time::Duration::from_millis(u64::from(ms.max(1))))
    }

    /// Cycle time of a message, ms (the profile's override or the DBC's).
    pub fn cycle_ms(&self, msg: usize) -> u32 {
        self.cycle_ms.get(msg).copied().unwrap_or(0)
    }

    /// The identifier of a group's message, when mapped.
    pub fn id_of(&self, g: Group) -> Option<Id> {
        self.message_of(g).and_then(id_of)
    }

    /// Encodes a group's message from `v`, with the next alive counter and
    /// CRC where the profile protects it. `None` when the group is not
    /// mapped (an optional group a rig does not carry).
    pub fn encode(&self, g: Group, v: &Values, tx: Option<&mut E2eSender>) -> Option<CanFrame> {
        self.encode_group(g, &v.0[group_signals(g)], tx)
    }

    /// [`Rig::encode`] from the group's own values: `vals[i]` is the i-th
    /// signal of the group in [`SIGNALS`] order (missing ones read 0).
    pub fn encode_group(&self, g: Group, vals: &[f64], tx: Option<&mut E2eSender>) -> Option<CanFrame> {
        let gi = group_index(g);
        let mi = self.group_msg[gi]?;
        let m = &self.plan.messages[mi];
        let counter = self.e2e[mi].as_ref().zip(tx).map(|(e, tx)| (e, u64::from(tx.next_counter_to(e.counter_max))));
        let mut buf = [0u8; MAX_PAYLOAD];
        // `compile` keeps every message within 64 bytes.
        let n = m.size.min(MAX_PAYLOAD);
        if n <= 8 {
            // A payload of up to 8 bytes is built as one little-endian and
            // one big-endian word.
            let (mut le, mut be) = (0u64, 0u64);
            for f in &self.fields[gi] {
                if let (Some(sw), Some(muxv)) = (f.switch, f.plan.mux) {
                    sw.or_bits64(&mut le, &mut be, muxv);
                }
                let v = vals.get(f.value).copied().unwrap_or(0.0);
                f.plan.layout.or_bits64(&mut le, &mut be, f.plan.raw_bits(v * f.from_internal));
            }
            if let Some((e, c)) = counter {
                m.signals[e.counter].layout.or_bits64(&mut le, &mut be, c);
            }
            buf[..8].copy_from_slice(&(le | be.swap_bytes()).to_le_bytes());
        } else {
            // A CAN FD payload: each signal through its 16-byte window.
            let d = &mut buf[..n];
            for f in &self.fields[gi] {
                if let (Some(sw), Some(muxv)) = (f.switch, f.plan.mux) {
                    sw.put_bits(d, muxv);
                }
                let v = vals.get(f.value).copied().unwrap_or(0.0);
                f.plan.layout.put_bits(d, f.plan.raw_bits(v * f.from_internal));
            }
            if let Some((e, c)) = counter {
                m.signals[e.counter].layout.put_bits(d, c);
            }
        }
        // Protected when the profile says so and the caller counts; the CRC
        // is one whole byte inside the payload (checked by `compile`).
        if let Some((e, _)) = counter.filter(|(e, _)| e.crc.is_some() && e.crc_byte < n) {
            buf[e.crc_byte] = e2e::crc_except(e.data_id, &buf[..n], e.crc_byte);
        }
        frame_of(m, &buf[..n])
    }

    /// Decodes a frame into its group's values (absent optional signals
    /// read 0). No E2E check: see [`Rig::e2e`].
    pub fn decode_values(&self, frame: &CanFrame, v: &mut Values) -> Result<Group, CodecError> {
        let mut local = [0.0; MAX_GROUP];
        let g = self.decode_group(frame, &mut local)?;
        let r = group_signals(g);
        let n = r.len();
        v.0[r].copy_from_slice(&local[..n]);
        Ok(g)
    }

    /// Decodes a frame into its group's own values (`out[i]` is the i-th
    /// signal of the group in [`SIGNALS`] order; unmapped ones are left as
    /// they are).
    pub fn decode_group(&self, frame: &CanFrame, out: &mut [f64; MAX_GROUP]) -> Result<Group, CodecError> {
        let id = frame.raw_id();
        let mi = self.plan.index_of(id, frame.is_extended()).ok_or(CodecError::UnknownId { id })?;
        let m = &self.plan.messages[mi];
        let g = self.msg_group[mi].ok_or(CodecError::UnknownId { id })?;
        let data = frame.data();
        if data.len() != m.size {
            return Err(CodecError::WrongLength { id, expected: m.size, received: data.len() });
        }
        let fields = &self.fields[group_index(g)];
        if data.len() > 8 {
            // A CAN FD payload: each signal through its 16-byte window.
            for f in fields {
                if let (Some(sw), Some(muxv)) = (f.switch, f.plan.mux) {
                    if sw.get_bits(data) != muxv {
                        continue;
                    }
                }
                if let Some(o) = out.get_mut(f.value) {
                    *o = f.plan.physical(f.plan.layout.get_bits(data)) * f.to_internal;
                }
            }
            return Ok(g);
        }
        let le = word(data);
        let be = le.swap_bytes();
        for f in fields {
            if let (Some(sw), Some(muxv)) = (f.switch, f.plan.mux) {
                if sw.get_bits64(le, be) != muxv {
                    continue;
                }
            }
            if let Some(o) = out.get_mut(f.value) {
                *o = f.plan.physical(f.plan.layout.get_bits64(le, be)) * f.to_internal;
            }
        }
        Ok(g)
    }

    /// Decodes a frame into the typed message of its group.
    pub fn decode(&self, frame: &CanFrame) -> Result<Decoded, CodecError> {
        let mut v = [0.0; MAX_GROUP];
        let g = self.decode_group(frame, &mut v)?;
        Ok(typed(g, &v))
    }
}

/// A payload of up to 8 bytes as one little-endian word (zero-padded).
fn word(data: &[u8]) -> u64 {
    let mut padded = [0u8; 8];
    let n = data.len().min(8);
    padded[..n].copy_from_slice(&data[..n]);
    u64::from_le_bytes(padded)
}

/// Most signals in one group (the controller status).
pub const MAX_GROUP: usize = 20;

/// What encoding and decoding a group need, from its routes.
fn fields_of(plan: &Plan, routes: &[Option<Route>; N_SIGNALS], g: Group) -> Vec<Field> {
    group_signals(g)
        .filter_map(|s| {
            let r = routes[s]?;
            let m = &plan.messages[r.msg];
            let sp = m.signals[r.sig].clone();
            let switch = sp.mux.and(m.multiplexor).map(|x| m.signals[x].layout);
            let value = s - group_signals(g).start;
            Some(Field { value, plan: sp, switch, to_internal: r.to_internal, from_internal: 1.0 / r.to_internal })
        })
        .collect()
}

/// Signals routed so far, while a profile compiles.
struct Routing {
    routes: [Option<Route>; N_SIGNALS],
    group_msg: [Option<usize>; Group::ALL.len()],
    msg_group: Vec<Option<Group>>,
}

impl Routing {
    /// Routes one `[signals]` entry, or says what is wrong with it.
    fn add(&mut self, plan: &Plan, m: &SignalMap, wheel_radius_m: f64) -> Result<(), String> {
        let info = &SIGNALS[m.sig];
        let (mi, msg) = plan
            .message(&m.message)
            .ok_or_else(|| format!("message \"{}\" is not in {}", m.message, plan.source_name))?;
        let (si, sig) =
            msg.signal(&m.signal).ok_or_else(|| format!("message {} has no signal \"{}\"", m.message, m.signal))?;
        if self.routes[m.sig].is_some() {
            return Err("mapped twice".into());
        }
        if let Some(other) = self.routes.iter().position(|r| r.is_some_and(|r| r.msg == mi && r.sig == si)) {
            return Err(format!("{}.{} is already mapped to {}", m.message, m.signal, SIGNALS[other].key));
        }
        let gi = group_index(info.group);
        match (self.group_msg[gi], self.msg_group[mi]) {
            (Some(g), _) if g != mi => {
                let other = &plan.messages[g].name;
                return Err(format!("the {:?} signals must all be in one message: others are in {other}", info.group));
            }
            (_, Some(g)) if g != info.group => {
                return Err(format!(
                    "message {} already carries the {g:?} signals; one message carries one group",
                    m.message
                ));
            }
            _ => {}
        }
        let unit = m.unit.as_deref().unwrap_or(&sig.unit);
        let to_internal = units::factor(info.quantity, unit, wheel_radius_m)?;
        self.group_msg[gi] = Some(mi);
        self.msg_group[mi] = Some(info.group);
        self.routes[m.sig] = Some(Route { msg: mi, sig: si, to_internal });
        Ok(())
    }
}

/// The frame of a message with this payload: CAN FD (with its bit-rate
/// switch) when the DBC says so, classic otherwise.
fn frame_of(m: &MessagePlan, data: &[u8]) -> Option<CanFrame> {
    let id = id_of(m)?;
    if m.fd {
        CanFrame::fd(id, data, m.brs)
    } else {
        CanFrame::new(id, data)
    }
}

fn id_of(m: &MessagePlan) -> Option<Id> {
    if m.extended {
        ExtendedId::new(m.id).map(Id::Extended)
    } else {
        u16::try_from(m.id).ok().and_then(StandardId::new).map(Id::Standard)
    }
}

fn e2e_plan(
    msg: &MessagePlan,
    e: &E2eMap,
    routes: &[Option<Route>; N_SIGNALS],
    mi: usize,
) -> Result<Option<E2ePlan>, (&'static str, String)> {
    let Some(profile) = e.profile else { return Ok(None) };
    let find = |field: &'static str, name: &Option<String>| -> Result<usize, (&'static str, String)> {
        let name = name.as_deref().ok_or((field, "required by this profile".to_string()))?;
        let (i, _) = msg.signal(name).ok_or((field, format!("message {} has no signal \"{name}\"", msg.name)))?;
        if routes.iter().flatten().any(|r| r.msg == mi && r.sig == i) {
            return Err((field, format!("{name} is also mapped as a value")));
        }
        Ok(i)
    };
    let counter = find("counter", &e.counter)?;
    let cs = &msg.signals[counter];
    if cs.layout.bits > 8 || cs.scaling.signed {
        return Err(("counter", format!("{}: an alive counter is an unsigned signal of at most 8 bits", cs.name)));
    }
    let counter_max = cs.scaling.raw_max.clamp(1, 255) as u8;
    let (crc, crc_byte) = match profile {
        E2eProfile::Counter => (None, 0),
        E2eProfile::Crc8J1850 => {
            let c = find("crc", &e.crc)?;
            if c == counter {
                return Err(("crc", format!("{} is the counter too: the CRC needs its own byte", msg.signals[c].name)));
            }
            let l = &msg.signals[c].layout;
            let aligned = l.bits == 8
                && match l.order {
                    crate::can::plan::ByteOrder::Intel => l.start_bit.is_multiple_of(8),
                    crate::can::plan::ByteOrder::Motorola => l.start_bit % 8 == 7,
                };
            if !aligned {
                return Err((
                    "crc",
                    format!("{}: a CRC-8 takes one whole byte (8 bits on a byte boundary)", msg.signals[c].name),
                ));
            }
            (Some(c), usize::from(l.start_bit / 8))
        }
    };
    Ok(Some(E2ePlan { profile, crc, crc_byte, counter, counter_max, data_id: e.data_id }))
}

fn flag(v: f64) -> bool {
    v > 0.5
}

fn typed(g: Group, local: &[f64; MAX_GROUP]) -> Decoded {
    // Group-local values seen through signal indices.
    let base = group_signals(g).start;
    let get = |s: Sig| local.get((s as usize).wrapping_sub(base)).copied().unwrap_or(0.0);
    let wheels = |s: Sig| {
        let i = (s as usize).wrapping_sub(base);
        let at = |k: usize| local.get(i.wrapping_add(k)).copied().unwrap_or(0.0);
        [at(0), at(1), at(2), at(3)]
    };
    let w = |s| Wheels(wheels(s));
    let f = |s| Wheels(wheels(s).map(flag));
    match g {
        Group::WheelSpeeds => Decoded::WheelSpeeds(WheelSpeedsMsg { speed_radps: w(Sig::WheelSpeedFl) }),
        Group::EcbCurrents => Decoded::EcbCurrents(EcbCurrentsMsg { current_a: w(Sig::EcbCurrentFl) }),
        Group::Chassis => {
            Decoded::Chassis(ChassisMsg { long_accel_mps2: get(Sig::LongAccel), pedal: get(Sig::BrakePedal) })
        }
        Group::Duty => Decoded::Duty(DutyMsg { duty: w(Sig::DutyFl), abs_active: f(Sig::AbsActiveFl) }),
        Group::Status => Decoded::Status(StatusMsg {
            abs_mode: f(Sig::AbsModeFl),
            state: match get(Sig::NodeState).round() as i64 {
                0 => NodeState::Idle,
                1 => NodeState::Armed,
                2 => NodeState::Running,
                _ => NodeState::SafeStop,
            },
            faults: Faults {
                wheel: f(Sig::FaultWheelFl),
                pedal: flag(get(Sig::FaultPedal)),
                accel: flag(get(Sig::FaultAccel)),
                all_wheels: flag(get(Sig::FaultAllWheels)),
                e2e: flag(get(Sig::FaultE2e)),
                implausible: flag(get(Sig::FaultImplausible)),
                second_sender: flag(get(Sig::FaultSecondSender)),
            },
            est_speed_mps: get(Sig::EstSpeed),
            slip: w(Sig::SlipFl),
        }),
        Group::TorqueCmd => Decoded::TorqueCmd(TorqueCmdMsg { torque_nm: w(Sig::TorqueCmdFl) }),
        Group::WheelTorques => Decoded::WheelTorques(WheelTorquesMsg { torque_nm: w(Sig::WheelTorqueFl) }),
        Group::Truth => Decoded::Truth(TruthMsg {
            speed_mps: get(Sig::TruthSpeed),
            distance_m: get(Sig::TruthDistance),
            time_s: get(Sig::TruthTime),
        }),
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn builtin_compiles() {
        let rig = Rig::try_builtin().unwrap();
        for g in Group::ALL {
            assert!(rig.message_of(g).is_some(), "{g:?}");
        }
        assert!(SIGNALS.iter().all(|s| rig.routes[Sig::by_key(s.key).unwrap()].is_some()));
    }
}
