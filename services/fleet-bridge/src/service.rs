//! The fleet bridge as a pipeline service: it observes the map and the
//! poses (off the real-time path: the mapper never waits for it) and sends
//! the pass under way to the fleet over Zenoh.
//!
//! Without a network the pipeline goes on as ever: Zenoh drops what it
//! cannot deliver, the next send of an open pass carries all the lost one
//! did, and a closed pass stays in the [`Outbox`] (on disk) and is sent
//! again every `resend_every_s`, by this run or the next, until the fleet
//! acknowledges it ([`fleet::service::Ack`]). After the map's end of
//! stream the bridge lingers up to `linger_s` for that acknowledgement.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use fleet::error::ZenohError;
use fleet::report::{PassReport, valid_vehicle_id};
use fleet::service::{Ack, ZenohSettings, ack_key, now_unix_nanos, vehicle_key};
use ipc_types::topics::{self, MAP, POSES};
use ipc_types::{MapState, PoseEvent, Stage};
use runtime::{Exit, Flow, Metrics, Service, ServiceReport, Subscriber, Task, Wake};
use serde::{Deserialize, Serialize};
use zenoh::Wait;

use crate::outbox::Outbox;
use fleet::pass::{PassBuilder, PassShape};

/// The bridge's settings (`[fleet_bridge]` of a pipeline TOML).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeConfig {
    /// Pipeline instance.
    pub instance: String,
    /// This vehicle's id (a key-expression chunk: no `/ * $ # ?`); by
    /// default the host name.
    pub vehicle: String,
    /// Zenoh: by default a peer connecting to a fleet on this machine
    /// (`tcp/127.0.0.1:7447`); a vehicle on the road names its router.
    pub zenoh: ZenohSettings,
    /// The outbox file (pass counter and passes owed), kept between runs.
    pub state: PathBuf,
    /// Send the open pass at most this often, seconds.
    pub send_every_s: f64,
    /// Send closed passes not yet acknowledged this often, seconds.
    pub resend_every_s: f64,
    /// After the map ends, wait this long for the fleet's acknowledgement, seconds.
    pub linger_s: f64,
    /// Beyond this distance from the path a cone is not expected to be heard, m.
    pub range_limit_m: f64,
    /// Path points at least this far apart, m.
    pub path_spacing_m: f64,
    /// Send each cone's anchor id.
    pub anchor_ids: bool,
    /// Farther than this from every cone the pass heard, the vehicle has
    /// left the zone: its pass closes and the next begins, m. Wider than a
    /// radio's reach (a cone heard again after its zone's pass closed would
    /// count in the next), far below the kilometres between zones.
    pub zone_exit_m: f64,
    /// Take the poses and the map as a stage that the pipeline waits on
    /// (a run that is not real time: every map and pose, the same passes
    /// every replay), not as an observer it never waits for (real time).
    pub lossless: bool,
    /// Write the service report (JSON) here when stopping.
    pub report: Option<PathBuf>,
    /// End once no input has had a publisher for this many seconds; 0: wait for ever.
    pub upstream_timeout_s: f64,
}

/// The host name, where it is a usable vehicle id.
fn host_name() -> Option<String> {
    let name = std::fs::read_to_string("/proc/sys/kernel/hostname").ok()?;
    let name = name.trim();
    valid_vehicle_id(name).then(|| name.to_string())
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            instance: topics::default_instance(),
            vehicle: host_name().unwrap_or_else(|| "vehicle".into()),
            zenoh: ZenohSettings { connect: vec!["tcp/127.0.0.1:7447".into()], ..ZenohSettings::default() },
            state: PathBuf::from("state/fleet-outbox.json"),
            send_every_s: 1.0,
            resend_every_s: 2.0,
            linger_s: 10.0,
            range_limit_m: 40.0,
            path_spacing_m: 5.0,
            anchor_ids: true,
            zone_exit_m: 150.0,
            lossless: false,
            report: None,
            upstream_timeout_s: runtime::DEFAULT_UPSTREAM_TIMEOUT.as_secs_f64(),
        }
    }
}

/// What stops the fleet bridge.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BridgeError {
    /// A setting is out of its range (named, with what it may be).
    #[error("[fleet_bridge] {0}")]
    Setting(String),
    /// The outbox could not be opened or kept.
    #[error(transparent)]
    Outbox(#[from] crate::outbox::OutboxError),
    /// Zenoh failed.
    #[error(transparent)]
    Zenoh(#[from] fleet::error::ZenohError),
    /// The runtime failed (a topic, a node, the report).
    #[error(transparent)]
    Runtime(#[from] runtime::RuntimeError),
}

impl BridgeConfig {
    /// What is wrong with these settings, named.
    pub fn check(&self) -> Result<(), BridgeError> {
        if !valid_vehicle_id(&self.vehicle) {
            return Err(BridgeError::Setting(format!(
                "vehicle = {:?}: give a non-empty id without / * $ # or ?",
                self.vehicle
            )));
        }
        for (name, value) in [
            ("send_every_s", self.send_every_s),
            ("resend_every_s", self.resend_every_s),
            ("range_limit_m", self.range_limit_m),
            ("path_spacing_m", self.path_spacing_m),
            ("zone_exit_m", self.zone_exit_m),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(BridgeError::Setting(format!("{name} = {value}: must be above 0")));
            }
        }
        if !(self.linger_s.is_finite() && (0.0..=3600.0).contains(&self.linger_s)) {
            return Err(BridgeError::Setting(format!("linger_s = {}: must be 0 to 3600", self.linger_s)));
        }
        Ok(())
    }
}

/// What the bridge sent and heard, for its report.
#[derive(Debug, Default, Clone, Copy)]
struct Counters {
    open_sent: u64,
    closed_sent: u64,
    send_failures: u64,
    acks: u64,
    bad_acks: u64,
    passes_closed: u64,
    /// Passes closed because the vehicle left their zone (the rest: the map ended).
    zones_left: u64,
}

type AckSubscriber = zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;

struct BridgeTask {
    session: zenoh::Session,
    key: String,
    acks: AckSubscriber,
    builder: PassBuilder,
    outbox: Outbox,
    send_every: Duration,
    resend_every: Duration,
    linger: Duration,
    last_send: Option<Instant>,
    last_resend: Option<Instant>,
    closed_at: Option<Instant>,
    counters: Counters,
}

impl BridgeTask {
    fn send(&mut self, report: &PassReport) {
        let sent = serde_json::to_vec(report)
            .map_err(|e| e.to_string())
            .and_then(|body| self.session.put(&self.key, body).wait().map_err(|e| e.to_string()));
        match sent {
            Ok(()) if report.closed => self.counters.closed_sent += 1,
            Ok(()) => self.counters.open_sent += 1,
            Err(error) => {
                self.counters.send_failures += 1;
                tracing::warn!(pass = report.pass, error, "cannot send a pass report (it is sent again)");
            }
        }
    }

    fn take_acks(&mut self) -> Result<(), BridgeError> {
        while let Ok(Some(sample)) = self.acks.try_recv() {
            match serde_json::from_slice::<Ack>(&sample.payload().to_bytes()) {
                Ok(ack) => {
                    self.counters.acks += 1;
                    let gone = self.outbox.acknowledge(ack.pass)?;
                    if gone > 0 {
                        tracing::info!(pass = ack.pass, gone, "the fleet kept our closed passes");
                    }
                }
                Err(e) => {
                    self.counters.bad_acks += 1;
                    tracing::warn!(error = %e, "not an acknowledgement: ignored");
                }
            }
        }
        Ok(())
    }

    /// The map ended: close the pass under way and linger for its acknowledgement.
    fn close(&mut self) -> Result<(), BridgeError> {
        self.closed_at = Some(Instant::now());
        self.builder.catch_up(u64::MAX);
        self.close_pass()
    }

    /// Close the pass under way (unless it holds nothing) and send it.
    fn close_pass(&mut self) -> Result<(), BridgeError> {
        if self.builder.is_empty() {
            tracing::info!("the pass mapped nothing and drove nowhere: not sent");
            return Ok(());
        }
        let report = self.builder.report(self.outbox.next_pass(), true);
        self.outbox.close_pass(report.clone())?;
        self.counters.passes_closed += 1;
        tracing::info!(pass = report.pass, cones = report.cones.len(), "pass closed");
        self.send(&report);
        self.last_resend = Some(Instant::now());
        Ok(())
    }

    fn resend_due(&mut self) {
        if self.last_resend.is_some_and(|t| t.elapsed() < self.resend_every) {
            return;
        }
        self.last_resend = Some(Instant::now());
        for report in self.outbox.unacked().to_vec() {
            self.send(&report);
        }
    }
}

impl Task for BridgeTask {
    type Inputs = (Subscriber<PoseEvent>, Subscriber<MapState>);
    type Outputs = ();
    type Error = BridgeError;

    /// On every pose and map (cheap: a drain and a comparison; sends are
    /// paced by `send_every_s`), and every 100 ms for resends and the linger.
    fn wake(&self) -> Wake {
        Wake::OnInput
    }

    fn step(&mut self, inputs: &Self::Inputs, _: &mut (), _: &mut Metrics) -> Result<Flow, BridgeError> {
        let now = now_unix_nanos();
        let builder = &mut self.builder;
        inputs.0.drain(|p| builder.take_pose(p.lat_deg, p.lon_deg, p.t_nanos, now));
        inputs.1.drain(|m| builder.take_map(m, now));
        self.take_acks()?;
        if self.closed_at.is_none() {
            if inputs.1.ended() {
                self.close()?;
            } else if self.builder.left_zone() {
                self.close_pass()?;
                self.builder.start_next();
                self.counters.zones_left += 1;
            } else if self.builder.changed() && self.last_send.is_none_or(|t| t.elapsed() >= self.send_every) {
                self.last_send = Some(Instant::now());
                let report = self.builder.report(self.outbox.next_pass(), false);
                self.send(&report);
            }
        }
        self.resend_due();
        Ok(match self.closed_at {
            Some(t) if self.outbox.unacked().is_empty() || t.elapsed() >= self.linger => Flow::Stop,
            _ => Flow::Continue,
        })
    }

    /// Stopped before the map ended (a signal, upstream gone): the pass is
    /// over all the same.
    fn flush(&mut self, _exit: Exit, _: &mut (), _: &mut Metrics) -> Result<u64, BridgeError> {
        if self.closed_at.is_none() {
            self.close()?;
        }
        Ok(0)
    }

    fn finish(&mut self, metrics: &mut Metrics) -> Result<(), BridgeError> {
        let c = self.counters;
        for (name, value) in [
            ("open_sent", c.open_sent),
            ("closed_sent", c.closed_sent),
            ("send_failures", c.send_failures),
            ("acks", c.acks),
            ("bad_acks", c.bad_acks),
            ("passes_closed", c.passes_closed),
            ("zones_left", c.zones_left),
            ("unacked", self.outbox.unacked().len() as u64),
            ("outbox_dropped", self.outbox.dropped()),
            ("bad_poses", self.builder.bad_poses),
            ("unusable_cones", self.builder.unusable_cones),
            ("cones_less_earlier", self.builder.cones_less_earlier),
            ("cones_less_certain", self.builder.cones_less_certain),
            ("cones_counted_twice", self.builder.cones_counted_twice),
        ] {
            metrics.set(name, value);
        }
        if !self.outbox.unacked().is_empty() {
            tracing::warn!(
                unacked = self.outbox.unacked().len(),
                "closed passes not yet acknowledged: kept in the outbox for the next run"
            );
        }
        Ok(())
    }
}

/// Run the bridge until the map ends (and its pass is acknowledged, or the
/// linger passes) or a signal arrives.
pub fn run(config: &BridgeConfig) -> Result<ServiceReport, BridgeError> {
    config.check()?;
    let outbox = Outbox::open(&config.state, &config.vehicle)?;
    let session = zenoh::open(config.zenoh.config()?).wait().map_err(ZenohError::Open)?;
    let acks = session
        .declare_subscriber(ack_key(&config.vehicle))
        .wait()
        .map_err(|source| ZenohError::Subscribe { key: ack_key(&config.vehicle), source })?;
    let mut service = Service::new("fleet-bridge", Stage::Mapper, &config.instance, config.report.as_deref())?;
    service.set_upstream_timeout(runtime::config::upstream_timeout(config.upstream_timeout_s)?);
    let inputs = if config.lossless {
        (service.subscriber(POSES)?, service.subscriber(MAP)?)
    } else {
        (service.observer(POSES)?, service.observer(MAP)?)
    };
    tracing::info!(
        vehicle = config.vehicle,
        key = vehicle_key(&config.vehicle),
        connect = ?config.zenoh.connect,
        owed = outbox.unacked().len(),
        pass = outbox.next_pass(),
        "fleet bridge up"
    );
    let shape = PassShape {
        vehicle: config.vehicle.clone(),
        range_limit_m: config.range_limit_m,
        path_spacing_m: config.path_spacing_m,
        max_path_points: 2000,
        anchor_ids: config.anchor_ids,
        zone_exit_m: config.zone_exit_m,
    };
    let mut task = BridgeTask {
        key: vehicle_key(&config.vehicle),
        session,
        acks,
        builder: PassBuilder::new(shape),
        outbox,
        send_every: Duration::from_secs_f64(config.send_every_s),
        resend_every: Duration::from_secs_f64(config.resend_every_s),
        linger: Duration::from_secs_f64(config.linger_s),
        last_send: None,
        // Passes owed by an earlier run go out at the first step.
        last_resend: None,
        closed_at: None,
        counters: Counters::default(),
    };
    let report = service.run(inputs, (), &mut task)?;
    let closed = task.session.close().wait().map_err(ZenohError::Close);
    tracing::info!(exit = report.exit, unacked = task.outbox.unacked().len(), "fleet bridge stopped");
    closed?;
    Ok(report)
}
