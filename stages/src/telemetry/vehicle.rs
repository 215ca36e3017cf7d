//! Which vehicle's pose is the drone's. A MAVLink router, or a radio shared at a club field,
//! carries every vehicle on it; merged into one stream, two drones' poses make a σ of tens of
//! metres. So pose messages are taken from one system and component only: the ones given, or
//! the first heard sending a pose. The others are counted, each by its ids, and named once
//! when first heard.

use std::collections::BTreeMap;

#[derive(Debug, Default)]
pub struct VehicleFilter {
    /// The system and component wanted (0: the first heard).
    want: (u8, u8),
    chosen: Option<(u8, u8)>,
    /// Pose messages left out, by (system, component).
    others: BTreeMap<(u8, u8), u64>,
}

impl VehicleFilter {
    pub fn new(sysid: u8, compid: u8) -> Self {
        VehicleFilter { want: (sysid, compid), ..Default::default() }
    }

    /// Whether a pose message from `sysid`, `compid` is the drone's.
    pub fn admits(&mut self, sysid: u8, compid: u8) -> bool {
        let fits = |want: u8, id: u8| want == 0 || want == id;
        let chosen = match self.chosen {
            Some(c) => c,
            None if fits(self.want.0, sysid) && fits(self.want.1, compid) => *self.chosen.insert((sysid, compid)),
            None => (0, 0),
        };
        if chosen == (sysid, compid) {
            return true;
        }
        let n = self.others.entry((sysid, compid)).or_default();
        if *n == 0 {
            let following = self.chosen.map_or("none yet".to_string(), |(s, c)| format!("system {s}, component {c}"));
            eprintln!("telemetry: system {sysid}, component {compid} sends pose messages too; they are left out (following {following}; set sysid and compid to choose)");
        }
        *n += 1;
        false
    }

    /// Pose messages left out, all vehicles together.
    pub fn left_out(&self) -> u64 {
        self.others.values().sum()
    }

    /// The vehicle followed, if one has been heard.
    pub fn chosen(&self) -> Option<(u8, u8)> {
        self.chosen
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_vehicle_heard_is_followed_unless_one_is_given() {
        let mut f = VehicleFilter::new(0, 0);
        assert!(f.admits(1, 1));
        assert!(!f.admits(2, 1));
        assert!(!f.admits(1, 154), "another component of the same system");
        assert!(f.admits(1, 1));
        assert_eq!((f.left_out(), f.chosen()), (2, Some((1, 1))));
        let mut g = VehicleFilter::new(2, 0);
        assert!(!g.admits(1, 1));
        assert!(g.admits(2, 1));
        assert!(!g.admits(2, 2));
        assert_eq!((g.left_out(), g.chosen()), (2, Some((2, 1))));
    }
}
