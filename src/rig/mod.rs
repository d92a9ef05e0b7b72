//! Rig profiles at the edge: reading a profile file and its DBC
//! ([`profile`]), a starting profile from a DBC ([`template`]) and the
//! `abs-hil rig` commands ([`cmd`]). The compiled profile, [`Rig`], is pure
//! and lives with the codecs in [`crate::can::rig`].

pub mod cmd;
pub mod profile;
pub mod template;

pub use crate::can::rig::{
    E2eMap, E2ePlan, E2eProfile, Mapping, Rig, RigError, Route, SignalMap, BUILTIN_BITRATE_BPS, MAX_GROUP,
};
pub use crate::can::signals::{Group, Quantity, Sig, SigInfo, Values, N_SIGNALS, SIGNALS};
pub use crate::can::units;
