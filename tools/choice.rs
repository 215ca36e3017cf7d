//! Command-line values decoded as a graph file's are, so that each is parsed once, where the
//! arguments are read, and a command takes exactly what a graph's parameter takes:
//! - a word (`--solver`, `--hold`, `--look`) through its table of words and values (the
//!   engine's `Choices`, or a command's own table), and `--help` lists the words;
//! - a value written as text (`--board 4x5`, `--board-mount`, `--source tlog:PATH`) through
//!   the type's own `TryFrom<String>`, with the same message a graph file gets.

use clap::builder::{PossibleValuesParser, TypedValueParser};
use posewatch_engine::stage::params::Choices;

/// A clap value parser for `C`'s words, giving the value a word stands for.
pub fn of<C: Choices>() -> impl TypedValueParser<Value = C> {
    table(C::CHOICES)
}

/// A clap value parser for the words of `choices`, giving the value a word stands for.
pub fn table<T: Copy + Send + Sync + 'static>(
    choices: &'static [(&'static str, T)],
) -> impl TypedValueParser<Value = T> {
    let words = choices.iter().map(|(w, _)| *w);
    PossibleValuesParser::new(words).map(move |w| {
        choices.iter().find(|(c, _)| *c == w).map(|(_, v)| *v).expect("clap let only the table's words through")
    })
}

/// A clap value parser for a type a graph file writes as text, decoded by its `TryFrom`.
pub fn text<T: TryFrom<String, Error = String>>(arg: &str) -> Result<T, String> {
    T::try_from(arg.to_string())
}

/// The word `choices` has for `value`, as the command line takes it.
pub fn word<T: PartialEq>(choices: &[(&'static str, T)], value: T) -> &'static str {
    choices.iter().find(|(_, v)| *v == value).map_or("?", |(w, _)| w)
}
