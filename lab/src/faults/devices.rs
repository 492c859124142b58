//! Faults of live devices: the drive sent as a DWM1001 (`lec` lines) and an
//! RTK/INS unit (NMEA GGA and HDT) would send it, in real time, over real
//! pseudo-terminals reached through a stable path (as `/dev/serial/by-id/…`
//! links are), and one of them unplugged for a while: its pty closed, the
//! path gone, then a new pty behind the same path, as a USB device
//! re-enumerates. What the device sent while unplugged never reaches the
//! host; the run must say it lost something, and go on when the device is back.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use formats::eventlog::Event;
use serialport::SerialPort as _;

/// The two ports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Port {
    /// The UWB module.
    Uwb,
    /// The GNSS/INS unit.
    Gnss,
}

impl Port {
    fn index(self) -> usize {
        match self {
            Port::Uwb => 0,
            Port::Gnss => 1,
        }
    }

    /// Its name in the table.
    pub fn name(self) -> &'static str {
        match self {
            Port::Uwb => "UWB",
            Port::Gnss => "GNSS",
        }
    }
}

fn nmea(body: &str) -> String {
    let sum = body.bytes().fold(0u8, |a, b| a ^ b);
    format!("${body}*{sum:02X}\r\n")
}

/// Degrees as NMEA's `(d)ddmm.mmmmmmm` and hemisphere.
fn angle(deg: f64, width: usize, pos: char, neg: char) -> (String, char) {
    let a = deg.abs();
    let whole = a.floor();
    let minutes = (a - whole) * 60.0;
    (format!("{:0width$}{:010.7}", whole as u32, minutes, width = width), if deg < 0.0 { neg } else { pos })
}

/// The bytes each device sends for each event, with the event's sensor
/// time: a range as a one-anchor `lec` line, a pose as HDT then GGA (RTK
/// fixed, UTC from noon on).
pub fn device_lines(events: &[Event]) -> Vec<(u64, Port, String)> {
    let mut out = Vec::new();
    for e in events {
        match *e {
            Event::Range { t_nanos, anchor_id, range_m, .. } => {
                let line = format!("DIST,1,AN0,{anchor_id:04X},0.00,0.00,0.00,{range_m:.2}\r\n");
                out.push((t_nanos, Port::Uwb, line));
            }
            Event::Pose { t_nanos, lat_deg, lon_deg, heading_deg, sigma_m } => {
                let day_s = 43_200.0 + t_nanos as f64 / 1e9;
                let (h, m, s) = ((day_s / 3600.0).floor(), ((day_s % 3600.0) / 60.0).floor(), day_s % 60.0);
                let (lat, ns) = angle(lat_deg, 2, 'N', 'S');
                let (lon, ew) = angle(lon_deg, 3, 'E', 'W');
                let gga = nmea(&format!(
                    "GNGGA,{h:02}{m:02}{s:05.2},{lat},{ns},{lon},{ew},4,14,0.6,50.0,M,45.0,M,1.0,0001",
                    h = h as u32,
                    m = m as u32
                ));
                let hdt = nmea(&format!("GNHDT,{heading_deg:.3},T"));
                // The fix's error, where the drive has one, as GST before its GGA.
                let gst = sigma_m.map_or(String::new(), |e| {
                    nmea(&format!(
                        "GNGST,{h:02}{m:02}{s:05.2},1.0,{e:.4},{e:.4},0.0,{e:.4},{e:.4},{e:.4}",
                        h = h as u32,
                        m = m as u32
                    ))
                });
                out.push((t_nanos, Port::Gnss, format!("{hdt}{gst}{gga}")));
            }
            _ => {}
        }
    }
    out
}

/// A pty standing in for a device, reached through the link at `path`.
struct Device {
    path: PathBuf,
    master: Option<serialport::TTYPort>,
    slave: Option<serialport::TTYPort>,
}

impl Device {
    fn plug(path: &Path) -> anyhow::Result<Self> {
        let mut d = Self { path: path.to_path_buf(), master: None, slave: None };
        d.replug()?;
        Ok(d)
    }

    /// A new pty behind the same path (the link swapped in one rename).
    fn replug(&mut self) -> anyhow::Result<()> {
        let (master, slave) = serialport::TTYPort::pair().context("opening a pseudo-terminal")?;
        let name = slave.name().context("the pty has no name")?;
        let tmp = self.path.with_extension("new");
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(&name, &tmp).with_context(|| format!("linking {}", tmp.display()))?;
        std::fs::rename(&tmp, &self.path).with_context(|| format!("linking {}", self.path.display()))?;
        self.master = Some(master);
        self.slave = Some(slave);
        Ok(())
    }

    /// The device gone: its pty closed, its path removed.
    fn unplug(&mut self) {
        self.master = None;
        self.slave = None;
        let _ = std::fs::remove_file(&self.path);
    }

    fn send(&mut self, bytes: &[u8]) {
        if let Some(m) = self.master.as_mut() {
            // A device writes whether or not anyone reads.
            let _ = m.write_all(bytes);
        }
    }
}

/// The pipeline config for the two devices under `dir`.
pub fn pipeline_toml(dir: &Path) -> String {
    format!(
        "[ingest.source]\nkind = \"serial\"\nuwb_format = \"lec\"\nidle_timeout_s = 6.0\n\
         uwb = {{ path = \"{}\" }}\nnmea = {{ path = \"{}\" }}\n",
        dir.join("uwb").display(),
        dir.join("gnss").display()
    )
}

/// One port unplugged `at_s` into the drive for `for_s`.
#[derive(Debug, Clone, Copy)]
pub struct Unplug {
    /// Which.
    pub port: Port,
    /// Seconds into the drive.
    pub at_s: f64,
    /// Seconds it stays out.
    pub for_s: f64,
}

/// What is done to the devices on the way.
#[derive(Debug, Clone, Copy)]
pub enum DeviceFault {
    /// One port unplugged for a while.
    Unplug(Unplug),
    /// The GNSS unit sends what real receivers send beside the pose:
    /// satellites in view, DOP, text and time sentences, a proprietary one,
    /// and every fifth sentence with its `$` doubled (as an ST Teseo does).
    Chatter,
    /// Binary frames of another protocol (u-blox UBX) before every tenth sentence.
    BinaryJunk,
    /// The GNSS unit plugged in `after_s` after the pipeline started, before the drive.
    LatePlug {
        /// Seconds after the pipeline started.
        after_s: f64,
    },
}

impl DeviceFault {
    /// What was done, in words.
    pub fn describe(&self) -> String {
        match self {
            Self::Unplug(u) => {
                format!("{} unplugged {:.2} s into the drive, back {:.2} s later", u.port.name(), u.at_s, u.for_s)
            }
            Self::Chatter => "GSV, GSA, TXT, ZDA and proprietary sentences and doubled `$` from the GNSS unit".into(),
            Self::BinaryJunk => "UBX binary frames before every tenth NMEA sentence".into(),
            Self::LatePlug { after_s } => {
                format!("GNSS unit plugged in {after_s:.1} s after the pipeline started, before the drive")
            }
        }
    }

    /// `lines` as the devices send them under this fault.
    pub fn lines(&self, lines: &[(u64, Port, String)]) -> Vec<(u64, Port, String)> {
        let chatter = [
            nmea("GPGSV,3,1,11,03,03,111,00,04,15,270,00,06,01,010,00,13,06,292,00"),
            nmea("GNGSA,A,3,80,71,73,79,69,,,,,,,,1.83,1.09,1.47"),
            nmea("GPTXT,01,01,02,ANTSTATUS=OK"),
            nmea("GPZDA,120000.00,24,12,2026,00,00"),
            nmea("PUBX,00,081350.00,4717.113210,N,00833.915187,E"),
        ];
        let mut sentence = 0usize;
        lines
            .iter()
            .map(|(t, port, text)| {
                if *port != Port::Gnss {
                    return (*t, *port, text.clone());
                }
                let mut out = String::new();
                for line in text.split_inclusive("\r\n") {
                    sentence += 1;
                    match self {
                        Self::Chatter => {
                            if sentence.is_multiple_of(5) {
                                out.push('$');
                            }
                            out.push_str(line);
                            if sentence.is_multiple_of(4) {
                                out.push_str(&chatter[(sentence / 4) % chatter.len()]);
                            }
                        }
                        Self::BinaryJunk => {
                            if sentence.is_multiple_of(10) {
                                out.push_str("\u{b5}b\u{1}\u{7}\u{1c}\0\u{f0}\u{ff}\u{3}\u{9a}");
                            }
                            out.push_str(line);
                        }
                        Self::Unplug(_) | Self::LatePlug { .. } => out.push_str(line),
                    }
                }
                (*t, *port, out)
            })
            .collect()
    }
}

/// Both devices, plugged in: unplugged when dropped.
pub struct Plugged {
    _devices: [Device; 2],
}

/// Plug both devices in under `dir`, wait until `ready()` (the pipeline has
/// started), then send `lines` in real time, with `fault` done on the way;
/// the devices stay plugged in, silent, until the result is dropped.
pub fn play(
    dir: &Path,
    lines: &[(u64, Port, String)],
    fault: Option<DeviceFault>,
    ready: impl Fn() -> bool,
) -> anyhow::Result<Plugged> {
    std::fs::create_dir_all(dir)?;
    let late = match fault {
        Some(DeviceFault::LatePlug { after_s }) => Some(after_s),
        _ => None,
    };
    let gnss = dir.join("gnss");
    let mut devices = [Device::plug(&dir.join("uwb"))?, Device::plug(&gnss)?];
    if late.is_some() {
        devices[Port::Gnss.index()].unplug();
    }
    let wait = Instant::now();
    while !ready() {
        anyhow::ensure!(wait.elapsed() < Duration::from_secs(60), "the pipeline did not start within 60 s");
        std::thread::sleep(Duration::from_millis(50));
    }
    if let Some(after_s) = late {
        std::thread::sleep(Duration::from_secs_f64(after_s));
        devices[Port::Gnss.index()].replug()?;
    }
    let lines = fault.map_or_else(|| lines.to_vec(), |f| f.lines(lines));
    let unplug = match fault {
        Some(DeviceFault::Unplug(u)) => Some(u),
        _ => None,
    };
    // The reader threads open their ports within a second of starting (or of the port's arrival).
    std::thread::sleep(Duration::from_millis(1500));
    let t0 = lines.first().map_or(0, |l| l.0);
    let start = Instant::now();
    let mut state = unplug.map(|u| (u, false, false));
    for (t, port, bytes) in &lines {
        let at = Duration::from_nanos(t.saturating_sub(t0));
        if let Some(wait) = at.checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
        if let Some((u, out, back)) = state.as_mut() {
            let now_s = start.elapsed().as_secs_f64();
            if !*out && now_s >= u.at_s {
                devices[u.port.index()].unplug();
                *out = true;
            }
            if *out && !*back && now_s >= u.at_s + u.for_s {
                devices[u.port.index()].replug()?;
                *back = true;
            }
        }
        devices[port.index()].send(bytes.as_bytes());
    }
    Ok(Plugged { _devices: devices })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ingest_service::serial::{PortDecoder, UwbFormat};
    use std::collections::BTreeMap;

    #[test]
    fn the_device_lines_decode_back_to_the_events() {
        let events = vec![
            Event::Pose {
                t_nanos: 100_000_000,
                lat_deg: 48.1173,
                lon_deg: -11.5167,
                heading_deg: 87.25,
                sigma_m: None,
            },
            Event::Range { t_nanos: 150_000_000, anchor_id: 0x0C2A, range_m: 12.34, labels: None },
            Event::Pose {
                t_nanos: 200_000_000,
                lat_deg: -33.5,
                lon_deg: 151.2,
                heading_deg: 359.5,
                sigma_m: Some(0.02),
            },
        ];
        let lines = device_lines(&events);
        let (mut uwb, mut gnss) = (PortDecoder::uwb(UwbFormat::Lec), PortDecoder::nmea());
        let mut out = Vec::new();
        for (t, port, bytes) in &lines {
            match port {
                Port::Uwb => uwb.feed(bytes.as_bytes(), *t, &mut out),
                Port::Gnss => gnss.feed(bytes.as_bytes(), *t, &mut out),
            }
        }
        assert_eq!(out.len(), 3, "{out:?} {:?} {:?}", uwb.rejected(), gnss.rejected());
        match (out[0], out[1], out[2]) {
            (
                Event::Pose { lat_deg, lon_deg, heading_deg, sigma_m: None, .. },
                Event::Range { anchor_id, range_m, .. },
                Event::Pose { lat_deg: lat2, lon_deg: lon2, sigma_m, .. },
            ) => {
                assert!(
                    sigma_m.is_some_and(|s| (s - 0.02).abs() < 1e-12),
                    "the fix's error travels as GST: {sigma_m:?}"
                );
                assert!((lat_deg - 48.1173).abs() < 1e-8 && (lon_deg + 11.5167).abs() < 1e-8, "{lat_deg} {lon_deg}");
                assert!((heading_deg - 87.25).abs() < 1e-9);
                assert_eq!((anchor_id, range_m), (0x0C2A, 12.34));
                assert!((lat2 + 33.5).abs() < 1e-8 && (lon2 - 151.2).abs() < 1e-8);
            }
            other => panic!("{other:?}"),
        }
    }

    /// The poses the GNSS lines of `lines` decode to, and what was refused and ignored.
    fn gnss_decoded(lines: &[(u64, Port, String)]) -> (Vec<Event>, BTreeMap<String, u64>, BTreeMap<String, u64>) {
        let mut gnss = PortDecoder::nmea();
        let mut out = Vec::new();
        for (t, _, bytes) in lines.iter().filter(|l| l.1 == Port::Gnss) {
            gnss.feed(bytes.as_bytes(), *t, &mut out);
        }
        (out, gnss.rejected(), gnss.ignored())
    }

    #[test]
    fn chatter_is_ignored_and_junk_refused_with_every_pose_kept() {
        let events: Vec<Event> = (0..40u64)
            .map(|k| Event::Pose {
                t_nanos: (k + 1) * 100_000_000,
                lat_deg: 48.0 + k as f64 * 1e-6,
                lon_deg: 11.0,
                heading_deg: 90.0,
                sigma_m: None,
            })
            .collect();
        let lines = device_lines(&events);
        let (clean, refused, _) = gnss_decoded(&lines);
        assert_eq!((clean.len(), refused.len()), (40, 0), "{refused:?}");
        let (chatty, refused, ignored) = gnss_decoded(&DeviceFault::Chatter.lines(&lines));
        assert_eq!(chatty, clean, "the same poses");
        assert!(refused.is_empty(), "{refused:?}");
        for kind in ["GSV", "GSA", "TXT", "ZDA", "proprietary"] {
            assert!(ignored.get(kind).is_some_and(|n| *n > 0), "{kind}: {ignored:?}");
        }
        let (junky, refused, _) = gnss_decoded(&DeviceFault::BinaryJunk.lines(&lines));
        assert_eq!(junky, clean, "the same poses");
        assert_eq!(refused.get("nmea_junk"), Some(&8), "{refused:?}");
    }
}
