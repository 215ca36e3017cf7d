//! How a command fails, and so which exit code it ends with.

/// How a subcommand failed: bad input (exit 2), a failure while running (exit 1), a run
/// that went to its end but lost messages it was told to keep (exit 3), or a stage process
/// that failed (the exit status of its kind of fault, which its supervisor reads).
pub enum Failure {
    Input(String),
    Run(String),
    DataLost(String),
    Stage(posewatch_engine::error::StageError),
}

impl From<posewatch_stages::study::pipeline::StudyError> for Failure {
    fn from(e: posewatch_stages::study::pipeline::StudyError) -> Self {
        use posewatch_stages::study::pipeline::StudyError;
        match e {
            StudyError::Input(m) => Failure::Input(m),
            StudyError::Run(m) => Failure::Run(m),
        }
    }
}
