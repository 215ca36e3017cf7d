//! Vicon Nexus ingest on a real export (`mocap/nexus_markers.csv` of the shared data: 100 Hz, 51
//! markers, 580 frames, 915 empty cells; an 8-marker rigid box `boite:*` and a person).

mod common;

use nalgebra::Vector3;
use posewatch_stages::study::mocap::{rigid_body, Nexus};

use common::*;

const BOX: [&str; 8] = [
    "boite:gauche_ext",
    "boite:gauche_int",
    "boite:droite_int",
    "boite:droite_ext",
    "boite:avant_gauche",
    "boite:avant_droit",
    "boite:arriere_droit",
    "boite:arriere_gauche",
];

fn export() -> Nexus {
    let path = shared_data("mocap/nexus_markers.csv");
    Nexus::parse(&path.display().to_string(), &std::fs::read_to_string(&path).unwrap()).unwrap()
}

/// The layout of the box: its markers in the first frame that sees them all, about their centroid.
fn layout(n: &Nexus) -> Vec<Vector3<f64>> {
    let f = (0..n.frames()).find(|&f| BOX.iter().all(|m| n.marker(m).unwrap()[f].is_some())).unwrap();
    let p: Vec<Vector3<f64>> = BOX.iter().map(|m| n.marker(m).unwrap()[f].unwrap()).collect();
    let c = p.iter().sum::<Vector3<f64>>() / p.len() as f64;
    p.iter().map(|q| q - c).collect()
}

#[test]
fn reads_the_export_by_marker_name_in_metres() {
    let n = export();
    assert_eq!((n.rate_hz, n.names.len(), n.frames()), (100.0, 51, 580));
    let empty: usize = n.tracks.iter().map(|t| t.iter().filter(|p| p.is_none()).count()).sum();
    assert_eq!(empty * 3, 915, "every lost marker sample is three empty cells");
    // First row: boite:gauche_ext at (44.1628, -276.862, 675.697) mm.
    let p = n.marker("boite:gauche_ext").unwrap()[0].unwrap();
    assert!((p - Vector3::new(0.0441628, -0.276862, 0.675697)).norm() < 1e-12);
    assert!(n.marker("boite:nope").is_none());
}

/// The box is rigid: fitted to its own layout, its markers sit within 3 mm RMS in every
/// frame that sees three of them (marker reconstruction noise is ~1 mm; the bound leaves
/// room for soft-tissue-free but imperfect tracking). Two markers swapped in the layout
/// (a labelling mistake) push the residual past 10 mm in those frames: caught.
#[test]
fn the_box_is_a_rigid_body_and_a_swapped_marker_is_caught() {
    let n = export();
    let layout = layout(&n);
    let poses = rigid_body(&n, &BOX, &layout).unwrap();
    let rms: Vec<f64> = poses.iter().flatten().map(|p| p.rms_m).collect();
    assert!(rms.len() > 500, "{} frames with a pose", rms.len());
    let worst = rms.iter().cloned().fold(0.0, f64::max);
    assert!(worst < 0.003, "worst residual {worst} m");
    let mut swapped = layout.clone();
    swapped.swap(0, 3);
    let bad: Vec<f64> = rigid_body(&n, &BOX, &swapped).unwrap().iter().flatten().map(|p| p.rms_m).collect();
    let median = {
        let mut b = bad.clone();
        b.sort_by(f64::total_cmp);
        b[b.len() / 2]
    };
    assert!(median > 0.01, "median residual with two markers swapped: {median} m");
}

/// Gaps: short ones are filled by interpolation and counted, long ones refused. Checked
/// where the truth is known: 8 frames cut out of a marker the cameras saw throughout come
/// back within 1 mm (the box moves slowly; 80 ms of it is nearly a straight line).
#[test]
fn short_gaps_are_filled_and_long_ones_refused() {
    let mut n = export();
    let m =
        (0..n.names.len()).find(|&i| n.tracks[i].iter().all(Option::is_some)).expect("a marker seen in every frame");
    let original = n.tracks[m].clone();
    for f in 200..208 {
        n.tracks[m][f] = None;
    }
    for f in 300..400 {
        n.tracks[m][f] = None;
    }
    let before: usize = n.tracks.iter().map(|t| t.iter().filter(|p| p.is_none()).count()).sum();
    let filled = n.fill_gaps(10);
    let after: usize = n.tracks.iter().map(|t| t.iter().filter(|p| p.is_none()).count()).sum();
    assert_eq!(before - after, filled.samples);
    for f in 200..208 {
        let err = (n.tracks[m][f].unwrap() - original[f].unwrap()).norm();
        assert!(err < 0.001, "frame {f}: filled {err} m off");
    }
    assert!(n.tracks[m][350].is_none(), "a 100-frame gap is not invented");
    assert!(
        filled.refused.iter().any(|(name, start, len)| name == &n.names[m] && *start == 300 && *len == 100),
        "{:?}",
        filled.refused
    );
}

#[test]
fn a_file_that_is_no_nexus_export_gets_a_clear_error() {
    let err = Nexus::parse("x.csv", "Frame,Sub Frame\n1,0\n").unwrap_err();
    assert!(err.contains("x.csv:1: expected `Trajectories`"), "{err}");
    let err = Nexus::parse("y.csv", "Trajectories\n100\n,,a:b,,\nFrame,Sub Frame,X,Y,Z\n,,mm,mm,mm\n1,0,1,2,oops\n")
        .unwrap_err();
    assert!(err.contains("y.csv:6: marker a:b: expected X,Y,Z numbers"), "{err}");
}
