//! The error model in a few lines for the terminal, as the study goes.

use crate::study::coverage::Judged;
use crate::study::extrapolation::Method;
use crate::study::model::Fitted;
use crate::study::sample;

/// The error model in a few lines for the terminal: the training set, the box and what it
/// leaves out, the roles, the test blocks' coverage, and the rule beyond the box.
pub fn model_lines(f: &Fitted) -> Vec<String> {
    let d = &f.domain;
    let worst = d.selection.p_values.iter().copied().fold(f64::INFINITY, f64::min);
    let mut lines = vec![format!(
        "error model: {} training samples (χ² p ≥ {worst:.2}), networks {}/{} and {}/{}; on the test blocks ({} samples) ±2σ holds {} of the errors",
        d.selection.train.len(),
        f.position.size.spread,
        f.position.size.neurons,
        f.orientation.size.spread,
        f.orientation.size.neurons,
        f.test[0].samples,
        f.test[0].coverage.map(|c| format!("{c:.3}")).join(" ")
    )];
    if d.cuts.is_empty() {
        lines.push(format!("error model: trained over the session's whole range ({} poses)", d.poses));
    } else {
        let cut = d
            .cuts
            .iter()
            .map(|c| {
                format!(
                    "{} to {:.3}…{:.3} (of {:.3}…{:.3})",
                    sample::INPUTS[c.dim],
                    c.kept.0,
                    c.kept.1,
                    c.session.0,
                    c.session.1
                )
            })
            .collect::<Vec<_>>()
            .join(", ");
        lines.push(format!("error model: no uniform training set spans the session; trained in the largest box that holds one: {cut}; {} of the session's {} poses are outside it, their bands extrapolated", d.outside, d.poses));
    }
    let r = &f.roles;
    let reached = |k: usize| (0..6).map(|dim| r.coverage.reached[k][dim]).sum::<usize>();
    let occupied: usize = r.coverage.occupied.iter().sum();
    lines.push(format!(
        "error model: blocks dealt by what they hold: train {}, validation {}, test {} blocks, reaching {}, {} and {} of the session's {occupied} occupied bins",
        r.blocks[0], r.blocks[1], r.blocks[2], reached(0), reached(1), reached(2)
    ));
    lines.push(motion_line(f));
    let e = &f.extrapolation;
    lines.push(match &e.judged {
        Some(j) => format!("error model: beyond the box, the `{}` rule (chosen on {} held-out poses outside it, where ±2σ holds {} of the errors)", method_name(e.method), j.samples, j.coverage.map(|c| format!("{c:.3}")).join(" ")),
        None if d.outside == 0 => "error model: beyond the box, the `ratio` rule (not judged: the session has no poses outside the box)".to_string(),
        None => format!(
            "error model: beyond the box, the `ratio` rule, not judged: {} validation and {} test poses outside the box, where each needs {}",
            f.validation_outside.len(),
            f.test_outside.len(),
            crate::study::extrapolation::MIN_JUDGED
        ),
    });
    lines
}

/// The motion factor and the test blocks' coverage per speed tercile, beside the pose-only model's.
fn motion_line(f: &Fitted) -> String {
    let t = &f.terciles;
    let worst = |j: &Judged| j.coverage.iter().copied().fold(f64::INFINITY, f64::min);
    let thirds = |j: &[Judged; 3]| j.iter().map(|j| format!("{:.3}", worst(j))).collect::<Vec<_>>().join(" / ");
    let knees = f.motion.knee_px_s.map(|k| k.map_or("-".to_string(), |k| format!("{k:.0}"))).join(" ");
    let speeds = format!("thirds of image speed split at {:.0} and {:.0} px/s", t.edges_px_s[0], t.edges_px_s[1]);
    match &t.pose_only {
        Some(p) => format!("error model: motion widens σ_pose (knees {knees} px/s); on the test blocks, {speeds}, the worst dimension's ±2σ holds {} (a model of the pose alone: {})", thirds(&t.model), thirds(p)),
        None => format!("error model: no growth of the error with the board's speed on the training blocks; on the test blocks, {speeds}, the worst dimension's ±2σ holds {}", thirds(&t.model)),
    }
}

fn method_name(m: Method) -> &'static str {
    match m {
        Method::Ratio => "ratio",
        Method::Inflated => "inflated",
    }
}
