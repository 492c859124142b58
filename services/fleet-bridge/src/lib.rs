//! The vehicle's end of the fleet: the mapper's map leaves the vehicle.
//!
//! * [`fleet::pass`] (pure, in the fleet crate): the map of the pass under
//!   way, and the tag's path, as a [`fleet::report::PassReport`].
//! * [`outbox`]: the vehicle's pass counter and its closed passes the fleet
//!   has not acknowledged yet, kept on disk so that a vehicle switched off
//!   before its link came back still sends them.
//! * [`service`]: the pipeline service (`conemap service fleet-bridge`):
//!   the map and poses from iceoryx2, reports out over Zenoh.
//!
//! A pass is one zone's: it closes when the vehicle leaves the zone (or
//! with the map's end of stream, or the service being stopped). While it is
//! open its whole map is sent every `send_every_s` when it changed (each send
//! supersedes the last, so one lost on the way is not missed); once closed it
//! is sent every `resend_every_s` until the fleet acknowledges it.

pub mod outbox;
pub mod service;
