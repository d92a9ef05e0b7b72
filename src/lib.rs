//! # abs-hil
//!
//! A hardware-in-the-loop CAN bench for antilock braking on an
//! eddy-current brake-by-wire vehicle, after Anwar & Zheng (IEEE Trans. Veh.
//! Tech. 56(3), 2007).
//!
//! The crate is a pure core with I/O at the edges:
//! - [`plant`]: vehicle, wheels, tires, ECB coils and sensors, `step(inputs, dt)`.
//! - [`control`]: supervisory, speed estimator, sliding-mode ABS and the ECB
//!   actuator controller, one `step` per control period.
//! - [`can`]: frames, codecs generated from `dbc/abs_hil.dbc`, E2E protection.
//! - [`node`]: the controller and plant nodes as frame-in, frame-out state
//!   machines that know nothing of sockets or clocks.
//! - [`bus`]: the bus trait and the in-process virtual bus.
//! - [`sim`], [`metrics`], [`scenario`], [`config`]: runs, scoring and inputs.
//! - [`matrix`], [`league`]: the sets of cases and `compare`/`sweep`, the
//!   controller league.
#![deny(missing_docs)]

pub mod bus;
pub mod calib;
pub mod can;
pub mod cli;
pub mod config;
pub mod control;
pub mod fault;
pub mod hil;
pub mod input;
pub mod league;
pub mod linux_can;
#[allow(unsafe_code)] // socket, bind and recv of a netlink socket for link events; each has a SAFETY note
pub mod linux_can_link;
#[allow(unsafe_code)] // one recvmsg call for the control messages (timestamp, drop count); it has a SAFETY note
pub mod linux_can_rx;
pub mod log;
pub mod logcmd;
pub mod logger;
pub mod matrix;
pub mod metrics;
pub mod node;
pub mod output;
pub mod plant;
pub mod plausibility;
pub mod plot;
pub mod report;
pub mod results;
pub mod rig;
#[allow(unsafe_code)] // libc calls for clock_nanosleep, SCHED_FIFO, affinity, mlockall; each has a SAFETY note
pub mod rt;
pub mod scenario;
pub mod sim;
pub mod stats;
pub mod suite;
pub mod time;
pub mod trace;
pub mod vehicle;
pub mod wheel;

/// Standard gravity.
pub const G_MPS2: f64 = 9.80665;
