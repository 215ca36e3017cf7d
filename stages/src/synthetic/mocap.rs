//! Motion capture of a synthetic session, for accuracy studies with known answers: markers
//! on the board and on the camera, as a Vicon would record them at 300 Hz, placed with
//! small unknown offsets from where their nominal layouts say, with marker noise, short
//! gaps, and a clock that started before the video.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::maths::rng::Rng;
use crate::study::mocap::Nexus;
use crate::synthetic::trajectory::Script;
use crate::vision::board::Board;

#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    pub rate_hz: f64,
    /// Motion-capture time of the first video frame (s): the clock offset to recover.
    pub lead_s: f64,
    /// Seconds recorded after the last frame.
    pub tail_s: f64,
    /// Marker noise σ per axis, metres.
    pub marker_noise_m: f64,
    /// Short gaps (1–10 samples each) scattered over all markers.
    pub short_gaps: usize,
    /// One gap of 0.2 s in a board marker, too long to fill.
    pub long_gap: bool,
    pub seed: u64,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            rate_hz: 300.0,
            lead_s: 1.2345,
            tail_s: 1.0,
            marker_noise_m: 3e-4,
            short_gaps: 20,
            long_gap: false,
            seed: 1,
        }
    }
}

/// Where everything really is: the answers a study must find.
#[derive(Debug, Clone, PartialEq)]
pub struct Placement {
    /// T_world_camera (the camera's optical frame in the motion-capture world).
    pub world_camera: Isometry3<f64>,
    /// T_cameramarkers_camera and T_boardmarkers_board: the placement offsets.
    pub marker_camera: Isometry3<f64>,
    pub marker_board: Isometry3<f64>,
    /// Nominal marker layouts, (name, position in the marker frame, m).
    pub camera_markers: Vec<(String, Vector3<f64>)>,
    pub board_markers: Vec<(String, Vector3<f64>)>,
}

fn rpy_deg(r: f64, p: f64, y: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(r.to_radians(), p.to_radians(), y.to_radians())
}

impl Placement {
    /// A camera on a tripod 1.1 m up, looking horizontally along the world's +y (z up); four
    /// markers on its housing and four at the corners of the board's printed area (one moved
    /// in, so the layout has no symmetry), each set a few millimetres and about a degree off
    /// its nominal frame.
    pub fn standard(board: &Board) -> Placement {
        // Camera axes in the world: x → +x, y (image down) → −z, z (optical) → +y.
        let look = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
            1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0,
        )));
        let (s, c, r) = (board.square_m, board.cols as f64, board.rows as f64);
        let named = |v: Vec<(&str, [f64; 3])>| v.into_iter().map(|(n, p)| (n.to_string(), Vector3::from(p))).collect();
        Placement {
            world_camera: Isometry3::from_parts(Translation3::new(0.5, -2.5, 1.1), look * rpy_deg(2.0, -1.0, 0.5)),
            marker_camera: Isometry3::from_parts(Translation3::new(0.012, -0.008, 0.025), rpy_deg(1.5, -0.8, 2.0)),
            marker_board: Isometry3::from_parts(Translation3::new(0.006, -0.004, 0.009), rpy_deg(0.7, -1.2, 0.5)),
            camera_markers: named(vec![
                ("Camera:C1", [-0.06, -0.03, -0.02]),
                ("Camera:C2", [0.06, -0.03, -0.02]),
                ("Camera:C3", [-0.05, 0.035, -0.02]),
                ("Camera:C4", [0.055, 0.04, 0.01]),
            ]),
            board_markers: named(vec![
                ("Board:B1", [-s, -s, 0.01]),
                ("Board:B2", [c * s, -s, 0.01]),
                ("Board:B3", [c * s, r * s, 0.01]),
                ("Board:B4", [-s + s / 2.0, r * s, 0.01]),
            ]),
        }
    }
}

/// The recording: every marker at every sample from time 0 to lead + video + tail.
pub fn record(script: &Script, video_s: f64, placement: &Placement, s: &Settings) -> Result<Nexus, String> {
    if !(s.rate_hz > 0.0 && s.lead_s >= 0.0 && s.tail_s >= 0.0 && s.marker_noise_m >= 0.0) {
        return Err(format!("motion capture at {} Hz, {} s lead, {} s tail, {} m noise: expected positive rate and non-negative times and noise", s.rate_hz, s.lead_s, s.tail_s, s.marker_noise_m));
    }
    if script.pose_at(0.0).is_none() {
        return Err("motion capture needs a board that moves smoothly: not the `random` trajectory".into());
    }
    let samples = ((s.lead_s + video_s + s.tail_s) * s.rate_hz).round() as usize;
    let world_cam_markers = placement.world_camera * placement.marker_camera.inverse();
    let markers: Vec<&(String, Vector3<f64>)> =
        placement.board_markers.iter().chain(&placement.camera_markers).collect();
    let mut tracks = vec![Vec::with_capacity(samples); markers.len()];
    let boards = placement.board_markers.len();
    for k in 0..samples {
        let mut rng = Rng::new(s.seed ^ 0x6d_6f_63_61_70, k as u64);
        let (r, t) = script.pose_at(k as f64 / s.rate_hz - s.lead_s).expect("checked above");
        let cam_board = Isometry3::from_parts(
            Translation3::from(t),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
        );
        let world_board_markers = placement.world_camera * cam_board * placement.marker_board.inverse();
        for (m, (_, p)) in markers.iter().enumerate() {
            let frame = if m < boards { world_board_markers } else { world_cam_markers };
            let noise = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * s.marker_noise_m;
            tracks[m].push(Some((frame * Point3::from(*p)).coords + noise));
        }
    }
    let mut rng = Rng::new(s.seed ^ 0x6761_7073, 0);
    // One gap per stretch of the recording, so that two never merge into a long one.
    let stretch = samples / s.short_gaps.max(1);
    for g in 0..if stretch > 12 { s.short_gaps } else { 0 } {
        let (m, len) = ((rng.next_u64() % markers.len() as u64) as usize, 1 + (rng.next_u64() % 10) as usize);
        let start = g * stretch + 1 + (rng.next_u64() % (stretch - 12) as u64) as usize;
        for slot in tracks[m].iter_mut().skip(start).take(len) {
            *slot = None;
        }
    }
    if s.long_gap {
        let len = (0.2 * s.rate_hz) as usize;
        for slot in tracks[1].iter_mut().skip(samples / 2).take(len) {
            *slot = None;
        }
    }
    Ok(Nexus { rate_hz: s.rate_hz, names: markers.iter().map(|(n, _)| n.clone()).collect(), tracks })
}
