//! How the tag's pose enters the network: the paper's absolute position, or
//! an encoding that cannot tell one site from another.
//!
//! The paper feeds `p_t / 50 m`, the tag's position in the local frame. A
//! model trained on one site can then learn where that site's anchors are
//! instead of how ranges go wrong, and a site at another place or heading is
//! outside everything it saw. The other encodings keep less:
//!
//! | encoding | the network sees | changes when the site is moved or turned |
//! |---|---|---|
//! | `absolute` | position in the local frame | yes |
//! | `start` | position relative to the stream's first pose | yes, turned (and a live stream's start is the drive's, so it grows without bound) |
//! | `velocity` | displacement since the previous bin, local frame | yes, turned |
//! | `motion` | speed and turn rate (per bin) | no |
//!
//! The encoding is applied before the network (which divides its pose input
//! by [`SCALE_M`]), in the batch pass episode by episode and in the
//! streaming form bin by bin, by the same [`PoseEncoder`], so the two forms
//! still agree; `absolute` passes the pose through unchanged, bit for bit.

use ndarray::{Array3, ArrayView3};
use serde::{Deserialize, Serialize};

use super::SCALE_M;

/// Displacements shorter than this (metres per bin) give no turn rate: the
/// heading of a standing vehicle's fix noise means nothing.
const MIN_TURN_STEP_M: f32 = 0.05;
/// Turn rate (radians per bin) is multiplied by this: 0.1 rad per 0.1 s bin, a
/// tight turn, becomes 1.
const TURN_GAIN: f32 = 10.0;

/// The network's pose input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PoseEncoding {
    /// The paper's: the position in the local frame.
    #[default]
    Absolute,
    /// The position relative to the stream's (in training: the episode's) first pose.
    Start,
    /// The displacement since the previous bin, metres, in the local frame.
    Velocity,
    /// Speed (metres per bin) and turn rate (radians per bin x 10): no position, no bearing.
    Motion,
}

/// Every encoding with its name.
pub const POSE_ENCODINGS: [(PoseEncoding, &str); 4] = [
    (PoseEncoding::Absolute, "absolute"),
    (PoseEncoding::Start, "start"),
    (PoseEncoding::Velocity, "velocity"),
    (PoseEncoding::Motion, "motion"),
];

impl PoseEncoding {
    /// Its name in files and on the command line.
    pub fn name(self) -> &'static str {
        POSE_ENCODINGS.iter().find(|(e, _)| *e == self).map_or("absolute", |(_, n)| n)
    }

    /// The encoded poses of a batch [B,T,2], each episode encoded from its first step.
    pub fn encode_episodes(self, pose: ArrayView3<f32>) -> Array3<f32> {
        let mut out = pose.to_owned();
        if self == Self::Absolute {
            return out;
        }
        for mut episode in out.outer_iter_mut() {
            let mut encoder = PoseEncoder::new(self);
            for mut row in episode.outer_iter_mut() {
                let e = encoder.next([row[0], row[1]]);
                row[0] = e[0];
                row[1] = e[1];
            }
        }
        out
    }
}

impl std::fmt::Display for PoseEncoding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for PoseEncoding {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        POSE_ENCODINGS.iter().find(|(_, n)| *n == s).map(|(e, _)| *e).ok_or_else(|| {
            let names: Vec<&str> = POSE_ENCODINGS.iter().map(|(_, n)| *n).collect();
            format!("unknown pose encoding `{s}` (one of {})", names.join(", "))
        })
    }
}

/// A stream's pose encoder: one pose per bin in, the network's pose input out
/// (in metres, as the network expects before its division by [`SCALE_M`]).
#[derive(Debug, Clone, Copy)]
pub struct PoseEncoder {
    encoding: PoseEncoding,
    first: Option<[f32; 2]>,
    previous: Option<[f32; 2]>,
    direction: Option<f32>,
}

impl PoseEncoder {
    /// A stream at its start.
    pub fn new(encoding: PoseEncoding) -> Self {
        Self { encoding, first: None, previous: None, direction: None }
    }

    /// The next bin's network pose from its tag position `pose` (metres).
    pub fn next(&mut self, pose: [f32; 2]) -> [f32; 2] {
        let first = *self.first.get_or_insert(pose);
        let step = self.previous.map_or([0.0, 0.0], |p| [pose[0] - p[0], pose[1] - p[1]]);
        self.previous = Some(pose);
        match self.encoding {
            PoseEncoding::Absolute => pose,
            PoseEncoding::Start => [pose[0] - first[0], pose[1] - first[1]],
            PoseEncoding::Velocity => [step[0] * SCALE_M, step[1] * SCALE_M],
            PoseEncoding::Motion => {
                let length = step[0].hypot(step[1]);
                let mut turn = 0.0;
                if length >= MIN_TURN_STEP_M {
                    let direction = step[1].atan2(step[0]);
                    if let Some(before) = self.direction {
                        let d = direction - before;
                        turn = d.sin().atan2(d.cos());
                    }
                    self.direction = Some(direction);
                }
                [length * SCALE_M, turn * TURN_GAIN * SCALE_M]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;

    /// A drive along a quarter circle, then moved and turned.
    fn drive(shift: [f32; 2], turn: f32) -> Array3<f32> {
        let (s, c) = turn.sin_cos();
        Array3::from_shape_fn((1, 40, 2), |(_, t, k)| {
            let a = t as f32 * 0.04;
            let p = [30.0 * a.sin(), 30.0 * (1.0 - a.cos())];
            let q = [c * p[0] - s * p[1] + shift[0], s * p[0] + c * p[1] + shift[1]];
            q[k]
        })
    }

    #[test]
    fn absolute_is_the_pose_and_names_round_trip() {
        let p = drive([3.0, 4.0], 0.0);
        assert_eq!(PoseEncoding::Absolute.encode_episodes(p.view()), p);
        for (e, name) in POSE_ENCODINGS {
            assert_eq!(name.parse::<PoseEncoding>(), Ok(e));
            assert_eq!(e.to_string(), name);
        }
        assert!("bearing".parse::<PoseEncoding>().unwrap_err().contains("motion"));
        let json: PoseEncoding = serde_json::from_str("\"velocity\"").expect("json");
        assert_eq!(json, PoseEncoding::Velocity);
    }

    #[test]
    fn motion_alone_ignores_where_the_site_is_and_which_way_it_faces() {
        let (here, there) = (drive([0.0, 0.0], 0.0), drive([500.0, -300.0], 1.3));
        let close = |a: &Array3<f32>, b: &Array3<f32>| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 2e-3 * SCALE_M);
        let motion = |p: &Array3<f32>| PoseEncoding::Motion.encode_episodes(p.view());
        assert!(close(&motion(&here), &motion(&there)));
        // It still sees the motion: a constant speed and a constant left turn.
        let m = motion(&here);
        assert!((m[[0, 10, 0]] / SCALE_M - 30.0 * 0.04).abs() < 1e-3, "{}", m[[0, 10, 0]]);
        assert!((m[[0, 10, 1]] / SCALE_M / TURN_GAIN - 0.04).abs() < 1e-3, "{}", m[[0, 10, 1]]);
        for moved in [PoseEncoding::Absolute, PoseEncoding::Start, PoseEncoding::Velocity] {
            assert!(!close(&moved.encode_episodes(here.view()), &moved.encode_episodes(there.view())), "{moved}");
        }
        // Start and velocity only forget the translation.
        let shifted = drive([500.0, -300.0], 0.0);
        for e in [PoseEncoding::Start, PoseEncoding::Velocity] {
            assert!(close(&e.encode_episodes(here.view()), &e.encode_episodes(shifted.view())), "{e}");
        }
    }

    #[test]
    fn the_stream_encoder_gives_the_batch_encoding() {
        let p = drive([10.0, 20.0], 0.4);
        for (e, _) in POSE_ENCODINGS {
            let batch = e.encode_episodes(p.view());
            let mut enc = PoseEncoder::new(e);
            for t in 0..p.dim().1 {
                let step = enc.next([p[[0, t, 0]], p[[0, t, 1]]]);
                assert_eq!(step, [batch[[0, t, 0]], batch[[0, t, 1]]], "{e} step {t}");
            }
        }
    }
}
