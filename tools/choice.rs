//! A command-line word read through the table a graph file's word is read through (the
//! engine's `Choices`), so that `--solver`, `--hold` or `--look` take exactly what a graph's
//! `solver`, `hold` or `look` take, and `--help` lists the same words.

use clap::builder::{PossibleValuesParser, TypedValueParser};
use posewatch_engine::stage::params::Choices;

/// A clap value parser for `C`'s words, giving the value a word stands for.
pub fn of<C: Choices>() -> impl TypedValueParser<Value = C> {
    PossibleValuesParser::new(C::words()).map(|w| C::parse(&w).expect("clap let only the table's words through"))
}
