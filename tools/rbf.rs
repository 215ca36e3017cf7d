//! `posewatch rbf train` and `posewatch rbf predict`: the seed's error model, a newrb RBF
//! network, from and to CSV files (a header row, one sample per row).

use std::path::{Path, PathBuf};

use nalgebra::DMatrix;
use posewatch_stages::study::rbf::{train, Network, Settings};

use crate::choice;
use crate::failure::Failure;

/// `--normalize`: none, or minmax (inputs and targets mapped to [−1, 1]).
const NORMALIZE: &[(&str, bool)] = &[("none", false), ("minmax", true)];

#[derive(clap::Subcommand)]
pub enum Command {
    /// Train a network (Matlab's newrb) on inputs and targets.
    Train(TrainArgs),
    /// The network's outputs for inputs.
    Predict(PredictArgs),
}

#[derive(clap::Args)]
pub struct TrainArgs {
    #[arg(long)]
    pub inputs: PathBuf,
    #[arg(long)]
    pub targets: PathBuf,
    /// Distance at which a neuron's output falls to 0.5.
    #[arg(long)]
    pub spread: f64,
    #[arg(long)]
    pub max_neurons: usize,
    /// Stop once the training MSE is below this.
    #[arg(long, default_value_t = 0.0)]
    pub goal: f64,
    /// minmax: map inputs and targets to [−1, 1] (stored in the model).
    #[arg(long = "normalize", default_value = "none", value_parser = choice::table(NORMALIZE), action = clap::ArgAction::Set, value_name = "NORMALIZE")]
    pub minmax: bool,
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(clap::Args)]
pub struct PredictArgs {
    #[arg(long)]
    pub model: PathBuf,
    #[arg(long)]
    pub inputs: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
}

/// The model file: the network and the names of its columns.
#[derive(serde::Serialize, serde::Deserialize)]
struct Model {
    inputs: Vec<String>,
    targets: Vec<String>,
    network: Network,
}

pub fn main(cmd: Command) -> Result<(), Failure> {
    match cmd {
        Command::Train(a) => train_main(a),
        Command::Predict(a) => predict_main(a),
    }
}

fn train_main(a: TrainArgs) -> Result<(), Failure> {
    let (inputs, p) = read_csv(&a.inputs)?;
    let (targets, t) = read_csv(&a.targets)?;
    if p.ncols() != t.ncols() {
        return Err(Failure::Input(format!(
            "{} has {} samples and {} has {}: expected one target row per input row",
            a.inputs.display(),
            p.ncols(),
            a.targets.display(),
            t.ncols()
        )));
    }
    let settings = Settings { goal: a.goal, spread: a.spread, max_neurons: a.max_neurons, minmax: a.minmax };
    let network = train(&p, &t, settings).map_err(Failure::Input)?;
    let mse = network.mse_history.last().copied().unwrap_or(f64::NAN);
    println!("{} neurons, training MSE {mse:.6e} → {}", network.centres.len(), a.out.display());
    let model = Model { inputs, targets, network };
    std::fs::write(&a.out, serde_json::to_string_pretty(&model).unwrap_or_default())
        .map_err(|e| Failure::Run(format!("{}: {e}", a.out.display())))
}

fn predict_main(a: PredictArgs) -> Result<(), Failure> {
    let text = std::fs::read_to_string(&a.model).map_err(|e| Failure::Input(format!("{}: {e}", a.model.display())))?;
    let model: Model = serde_json::from_str(&text)
        .map_err(|e| Failure::Input(format!("{}: not a posewatch RBF model: {e}", a.model.display())))?;
    let (names, x) = read_csv(&a.inputs)?;
    if names != model.inputs {
        return Err(Failure::Input(format!(
            "{}: columns {} where the model was trained on {}",
            a.inputs.display(),
            names.join(","),
            model.inputs.join(",")
        )));
    }
    let y = model.network.predict(&x).map_err(Failure::Input)?;
    let mut out = model.targets.join(",");
    out.push('\n');
    for j in 0..y.ncols() {
        out.push_str(&(0..y.nrows()).map(|o| y[(o, j)].to_string()).collect::<Vec<_>>().join(","));
        out.push('\n');
    }
    std::fs::write(&a.out, out).map_err(|e| Failure::Run(format!("{}: {e}", a.out.display())))
}

/// A CSV of numbers with a header row, as (column names, columns × samples).
fn read_csv(path: &Path) -> Result<(Vec<String>, DMatrix<f64>), Failure> {
    let name = path.display();
    let text = std::fs::read_to_string(path).map_err(|e| Failure::Input(format!("{name}: {e}")))?;
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header: Vec<String> = lines
        .next()
        .ok_or_else(|| Failure::Input(format!("{name}: empty (expected a header row, then one sample per row)")))?
        .split(',')
        .map(|s| s.trim().to_string())
        .collect();
    let mut values = Vec::new();
    for (k, line) in lines.enumerate() {
        let row: Vec<f64> = line.split(',').map(|v| v.trim().parse()).collect::<Result<_, _>>().map_err(|_| {
            Failure::Input(format!("{name}:{}: expected {} numbers, found `{line}`", k + 2, header.len()))
        })?;
        if row.len() != header.len() {
            return Err(Failure::Input(format!("{name}:{}: {} values for {} columns", k + 2, row.len(), header.len())));
        }
        values.extend(row);
    }
    let samples = values.len() / header.len().max(1);
    if samples == 0 {
        return Err(Failure::Input(format!("{name}: no samples under the header")));
    }
    Ok((header.clone(), DMatrix::from_column_slice(header.len(), samples, &values)))
}
