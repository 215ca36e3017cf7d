//! The synthetic world, where every answer is known: scripted board motion, an exact renderer,
//! a simulated quadcopter and synthetic motion capture. Only synthetic sources, tests and
//! `posewatch synth` use it; nothing the pipeline measures with depends on it.
//!
//! - [`trajectory`]: what each frame shows (the board's exact pose, absences, occlusions);
//! - [`look`]: how a picture looks apart from its geometry (background, light, lens, encoder);
//! - [`render`]: how it looks through a camera model, lens distortion included;
//! - [`sensor`]: what its lens, sensor and encoder make of the light (noise, defocus, JPEG);
//! - [`sequence`]: the two together, as `capture`'s synthetic source and `posewatch synth` use them;
//! - [`scene`]: the standard flight-test scene (camera below the drone, board under it);
//! - [`quad_sim`]: a loitering drone and its imperfect MAVLink pose estimate;
//! - [`sim_feed`]: the simulated drone's packets as a packet feed, with its truth beside them;
//! - [`mocap`]: a Vicon's view of a synthetic study session;
//! - [`avi`]: an MJPEG video of the camera's own JPEG frames;
//! - [`usb`]: which frames a USB camera delivers, and when the host stamps them.

pub mod avi;
pub mod look;
pub mod mocap;
pub mod quad_sim;
pub mod render;
pub mod scene;
pub mod sensor;
pub mod sequence;
pub mod sim_feed;
pub mod trajectory;
pub mod usb;
