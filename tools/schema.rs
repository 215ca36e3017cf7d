//! `posewatch schema`: the JSON Schema of graph files, from every stage kind's parameter
//! struct, for editors that check TOML as it is typed (docs/graphs.md).

use crate::failure::Failure;

pub fn main() -> Result<(), Failure> {
    let schema = posewatch_engine::graph::schema::graph_schema(&posewatch_stages::registry());
    println!("{}", serde_json::to_string_pretty(&schema).map_err(|e| Failure::Input(format!("schema: {e}")))?);
    Ok(())
}
