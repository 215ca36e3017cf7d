//! Motion capture as Vicon Nexus exports it (CSV "Trajectories": the rate, a row of
//! `Subject:Marker` names, one per X/Y/Z triple, a row of axis names, a units row, then a row
//! per frame; a marker the cameras lost is an empty cell). Markers are read by name, short
//! gaps are filled by interpolation (as the seed did) and long ones refused, and a rigid
//! body's pose is fitted to a named marker set's nominal layout (Kabsch, through
//! [`crate::study::align::umeyama`]), with a residual per frame that exposes a misplaced or swapped
//! marker.

use nalgebra::{Matrix3, Vector3};

use crate::study::align::umeyama;

#[derive(Debug, Clone, PartialEq)]
pub struct Nexus {
    pub rate_hz: f64,
    pub names: Vec<String>,
    /// Per marker, per frame: the position in metres, or None where the cameras lost it.
    pub tracks: Vec<Vec<Option<Vector3<f64>>>>,
}

/// What gap filling did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Filled {
    /// Marker samples filled by interpolation.
    pub samples: usize,
    /// Gaps left open, as (marker, first frame, length): longer than allowed, or at an end.
    pub refused: Vec<(String, usize, usize)>,
}

impl Nexus {
    pub fn parse(name: &str, text: &str) -> Result<Nexus, String> {
        let lines: Vec<&str> = text.lines().collect();
        let cells = |i: usize| -> Vec<&str> { lines.get(i).map_or(Vec::new(), |l| l.split(',').collect()) };
        if cells(0).first().map(|s| s.trim()) != Some("Trajectories") {
            return Err(format!("{name}:1: expected `Trajectories`, the first line of a Nexus trajectory export"));
        }
        let rate_hz: f64 = cells(1)
            .first()
            .and_then(|s| s.trim().parse().ok())
            .filter(|r: &f64| *r > 0.0)
            .ok_or_else(|| format!("{name}:2: expected the capture rate in Hz"))?;
        if cells(3).iter().take(2).map(|c| c.trim()).collect::<Vec<_>>() != ["Frame", "Sub Frame"] {
            return Err(format!(
                "{name}:4: expected `Frame,Sub Frame,X,Y,Z,…`, the axis row of a Nexus trajectory export"
            ));
        }
        let header = cells(2);
        let names: Vec<String> =
            header.iter().skip(2).step_by(3).map(|s| s.trim().to_string()).filter(|s| !s.is_empty()).collect();
        if names.is_empty() {
            return Err(format!("{name}:3: expected marker names `Subject:Marker`, one per X,Y,Z triple"));
        }
        let units = cells(4).get(2).map(|s| s.trim().to_lowercase()).unwrap_or_default();
        let scale = match units.as_str() {
            "mm" => 1e-3,
            "m" => 1.0,
            other => return Err(format!("{name}:5: units `{other}`: expected mm or m")),
        };
        let mut tracks = vec![Vec::new(); names.len()];
        for (k, line) in lines.iter().enumerate().skip(5) {
            if line.trim().is_empty() {
                continue;
            }
            let c: Vec<&str> = line.split(',').collect();
            for (m, track) in tracks.iter_mut().enumerate() {
                let get = |i: usize| c.get(2 + 3 * m + i).map(|s| s.trim()).unwrap_or("");
                let xyz = [get(0), get(1), get(2)];
                if xyz.iter().all(|v| v.is_empty()) {
                    track.push(None);
                    continue;
                }
                let v: Vec<f64> = xyz.iter().map(|v| v.parse::<f64>()).collect::<Result<_, _>>().map_err(|_| {
                    format!("{name}:{}: marker {}: expected X,Y,Z numbers, found `{}`", k + 1, names[m], xyz.join(","))
                })?;
                track.push(Some(Vector3::new(v[0], v[1], v[2]) * scale));
            }
        }
        Ok(Nexus { rate_hz, names, tracks })
    }

    /// The export as Nexus writes it (positions in mm), for `posewatch synth`.
    pub fn write(&self, w: &mut impl std::io::Write) -> std::io::Result<()> {
        let blank = ",".repeat(3 * self.names.len() + 1);
        writeln!(w, "Trajectories{blank}")?;
        writeln!(w, "{}{blank}", self.rate_hz)?;
        writeln!(w, ",,{},,", self.names.join(",,,"))?;
        writeln!(w, "Frame,Sub Frame{}", ",X,Y,Z".repeat(self.names.len()))?;
        writeln!(w, ",{}", ",mm,mm,mm".repeat(self.names.len()))?;
        for f in 0..self.frames() {
            write!(w, "{},0", f + 1)?;
            for track in &self.tracks {
                match track[f] {
                    Some(p) => write!(w, ",{:.4},{:.4},{:.4}", p.x * 1e3, p.y * 1e3, p.z * 1e3)?,
                    None => write!(w, ",,,")?,
                }
            }
            writeln!(w)?;
        }
        Ok(())
    }

    pub fn marker(&self, name: &str) -> Option<&[Option<Vector3<f64>>]> {
        self.names.iter().position(|n| n == name).map(|i| self.tracks[i].as_slice())
    }

    pub fn frames(&self) -> usize {
        self.tracks.first().map_or(0, Vec::len)
    }

    /// Fills every gap of at most `max_gap` frames between two seen samples, linearly.
    pub fn fill_gaps(&mut self, max_gap: usize) -> Filled {
        let mut filled = Filled::default();
        for (name, track) in self.names.iter().zip(&mut self.tracks) {
            let mut k = 0;
            while k < track.len() {
                if track[k].is_some() {
                    k += 1;
                    continue;
                }
                let start = k;
                while k < track.len() && track[k].is_none() {
                    k += 1;
                }
                let len = k - start;
                match (start.checked_sub(1).and_then(|i| track[i]), track.get(k).copied().flatten()) {
                    (Some(a), Some(b)) if len <= max_gap => {
                        for (i, slot) in track[start..k].iter_mut().enumerate() {
                            let f = (i + 1) as f64 / (len + 1) as f64;
                            *slot = Some(a + (b - a) * f);
                        }
                        filled.samples += len;
                    }
                    _ => filled.refused.push((name.clone(), start, len)),
                }
            }
        }
        filled
    }
}

/// A rigid body's pose in one frame: R, t with marker ≈ R·layout + t, and the RMS residual (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyPose {
    pub r: Matrix3<f64>,
    pub t: Vector3<f64>,
    pub rms_m: f64,
    /// How many of the body's markers the fit used.
    pub markers: usize,
}

/// The pose of the body whose markers `names` sit at `layout` (body frame, m), in every frame
/// where at least three of them are seen.
pub fn rigid_body(nexus: &Nexus, names: &[&str], layout: &[Vector3<f64>]) -> Result<Vec<Option<BodyPose>>, String> {
    let tracks: Vec<&[Option<Vector3<f64>>]> = names
        .iter()
        .map(|n| nexus.marker(n).ok_or_else(|| format!("no marker `{n}` in the export")))
        .collect::<Result<_, _>>()?;
    if layout.len() != names.len() || names.len() < 3 {
        return Err(format!(
            "{} markers with {} layout positions: expected the same number, at least 3",
            names.len(),
            layout.len()
        ));
    }
    Ok((0..nexus.frames())
        .map(|f| {
            let (body, seen): (Vec<Vector3<f64>>, Vec<Vector3<f64>>) =
                tracks.iter().zip(layout).filter_map(|(t, l)| t[f].map(|p| (*l, p))).unzip();
            if seen.len() < 3 {
                return None;
            }
            let (r, t, _) = umeyama(&body, &seen, false);
            let sse: f64 = body.iter().zip(&seen).map(|(b, s)| (r * b + t - s).norm_squared()).sum();
            Some(BodyPose { r, t, rms_m: (sse / seen.len() as f64).sqrt(), markers: seen.len() })
        })
        .collect())
}
