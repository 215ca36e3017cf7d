//! `posewatch report DIR`: the report of a flight ([`flight`]) from what the `compare` stage
//! wrote into DIR, or of several camera posts' folders ([`posts`]).

pub mod flight;
pub mod posts;

use crate::failure::Failure;

#[derive(clap::Args)]
pub struct Args {
    /// The folder a comparison wrote (posewatch compare --out, or posewatch run --out).
    pub dir: std::path::PathBuf,
    /// Also write report.mcap: the camera's poses with their bands as covariance, the drone's
    /// estimate and the deviations, as ROS 2 messages (Foxglove, ros2 bag play).
    #[arg(long)]
    pub mcap: bool,
}

pub fn main(a: Args) -> Result<(), Failure> {
    let posts = posts::posts_in(&a.dir);
    if a.dir.join("compare.json").is_file() || posts.is_empty() {
        flight::write(&a.dir, a.mcap).map_err(Failure::Input)?;
    } else {
        posts::write(&a.dir, &posts, a.mcap).map_err(Failure::Input)?;
    }
    if a.mcap {
        eprintln!("posewatch report: {}", a.dir.join("report.mcap").display());
    }
    eprintln!("posewatch report: {}", a.dir.join("report.html").display());
    Ok(())
}
