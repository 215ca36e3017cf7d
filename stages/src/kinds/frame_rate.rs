//! Frames taken at a rate by the camera's clock, so a replay at any pace takes the same ones.

pub struct FrameRate {
    every_s: f64,
    /// The camera time of the last frame taken.
    last_t: Option<f64>,
}

impl FrameRate {
    /// `hz` above 0, as the stage's check has it.
    pub fn new(hz: f64) -> FrameRate {
        FrameRate { every_s: 1.0 / hz, last_t: None }
    }

    /// Whether the frame at camera time `t_s` is taken (and if so, it is the last one taken).
    pub fn due(&mut self, t_s: f64) -> bool {
        // A source that starts again (a new video) starts again here.
        if self.last_t.is_some_and(|last| t_s >= last && t_s < last + self.every_s - 1e-6) {
            return false;
        }
        self.last_t = Some(t_s);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// At 2 a second from 30 frames a second: every 15th, whatever the pace they come at; a
    /// source starting again from 0 is taken from its first frame.
    #[test]
    fn every_nth_frame_by_the_camera_s_clock() {
        let mut r = FrameRate::new(2.0);
        let taken: Vec<u32> = (0..61).filter(|&k| r.due(k as f64 / 30.0)).collect();
        assert_eq!(taken, [0, 15, 30, 45, 60]);
        assert!(r.due(0.0) && !r.due(0.1) && r.due(0.5));
    }
}
