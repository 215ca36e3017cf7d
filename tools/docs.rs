//! `posewatch docs`: the reference pages in docs/ that are made from the code, so that they
//! cannot fall behind it: every command's options from the command line's own definition,
//! and every stage kind's ports and parameters from the registry and its schema. A test
//! checks that the shipped pages are what this prints.

use serde_json::Value;

use crate::failure::Failure;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Every command and its options, as Markdown (docs/cli.md).
    Cli,
    /// Every stage kind: its ports and parameters, as Markdown (docs/stage-kinds.md).
    Kinds,
}

pub fn main(command: Command, cli: clap::Command) -> Result<(), Failure> {
    let page = match command {
        Command::Cli => cli_page(cli),
        Command::Kinds => kinds_page(),
    };
    print!("{page}");
    Ok(())
}

const MADE_BY: &str = "<!-- Made by `posewatch docs";

fn cli_page(cli: clap::Command) -> String {
    let mut page = format!("{MADE_BY} cli > docs/cli.md`; edit the commands' doc comments in tools/, not this page. -->\n\n# Command reference\n\nEvery command's options, as `--help` prints them. What each command is for, with examples: [commands.md](commands.md).\n");
    let mut cli = cli.term_width(100);
    cli.build();
    command_sections(&cli, "", &mut page);
    page
}

/// A section per command that does something, subcommands after their parent.
fn command_sections(command: &clap::Command, parent: &str, page: &mut String) {
    let path =
        if parent.is_empty() { command.get_name().to_string() } else { format!("{parent} {}", command.get_name()) };
    let leaves: Vec<&clap::Command> =
        command.get_subcommands().filter(|c| !c.is_hide_set() && c.get_name() != "help").collect();
    if leaves.is_empty() || !parent.is_empty() {
        let help = command.clone().render_long_help().to_string();
        page.push_str(&format!("\n## `{path}`\n\n```text\n{}\n```\n", help.trim_end()));
    }
    for sub in leaves {
        command_sections(sub, &path, page);
    }
}

fn kinds_page() -> String {
    let registry = posewatch_stages::registry();
    let schema = posewatch_engine::graph::schema::graph_schema(&registry);
    let kinds = schema
        .pointer("/properties/stages/additionalProperties/oneOf")
        .and_then(Value::as_array)
        .cloned()
        .unwrap_or_default();
    let mut page = format!("{MADE_BY} kinds > docs/stage-kinds.md`; edit the kinds' parameter structs in stages/src/kinds/, not this page. -->\n\n# Stage kinds\n\nEvery kind a graph file may name, its ports and its parameters, as `posewatch check` reads them. How a graph file is written: [graphs.md](graphs.md). Besides its own, every stage takes `restart` (`never` or `on-failure`), `max_restarts` and, in a graph of several hosts, `host`.\n");
    for kind in registry.kinds() {
        page.push_str(&format!("\n## `{}`\n\n{}.\n", kind.name, kind.doc));
        let ports = |title: &str, ports: &[posewatch_engine::stage::ports::PortSpec]| {
            if ports.is_empty() {
                return String::new();
            }
            let list: Vec<String> = ports
                .iter()
                .map(|p| {
                    format!(
                        "`{}` ({}{})",
                        p.name,
                        p.msg.name,
                        if p.viewer { ", a viewer's: never holds its producer back" } else { "" }
                    )
                })
                .collect();
            format!("\n{title}: {}.\n", list.join(", "))
        };
        page.push_str(&ports("Inputs", kind.inputs));
        page.push_str(&ports("Outputs", kind.outputs));
        let Some(table) = kinds.iter().find(|k| k["title"] == kind.name) else { continue };
        page.push_str(&parameter_table(table));
    }
    page
}

/// The kind's own parameters (not the engine's keys every stage has), in the schema's order.
fn parameter_table(kind: &Value) -> String {
    const ENGINE_KEYS: [&str; 5] = ["kind", "inputs", "restart", "host", "max_restarts"];
    let required: Vec<&str> =
        kind["required"].as_array().map(|r| r.iter().filter_map(Value::as_str).collect()).unwrap_or_default();
    let Some(properties) = kind["properties"].as_object() else { return String::new() };
    let rows: Vec<String> = properties
        .iter()
        .filter(|(name, _)| !ENGINE_KEYS.contains(&name.as_str()))
        .map(|(name, p)| {
            let default = match (p.get("default"), required.contains(&name.as_str())) {
                (_, true) => "required".to_string(),
                (Some(Value::Null) | None, false) => "—".to_string(),
                (Some(d), false) => format!("`{d}`"),
            };
            format!("| `{name}` | {} | {default} | {} |", type_of(p), cell(p["description"].as_str().unwrap_or("")))
        })
        .collect();
    if rows.is_empty() {
        return "\nNo parameters of its own.\n".into();
    }
    format!("\n| parameter | type | default | what it is |\n| --- | --- | --- | --- |\n{}\n", rows.join("\n"))
}

/// A parameter's type in a few words: its choices, or its JSON type (a path, a list of …).
fn type_of(p: &Value) -> String {
    if let Some(choices) = p["enum"].as_array() {
        return choices
            .iter()
            .map(|c| format!("`{}`", c.as_str().map_or(c.to_string(), str::to_string)))
            .collect::<Vec<_>>()
            .join(" \\| ");
    }
    if let Some(any) = p["anyOf"].as_array().or(p["oneOf"].as_array()) {
        let kinds: Vec<String> = any.iter().filter(|a| a["type"] != "null").map(type_of).collect();
        return kinds.join(" or ");
    }
    if p["$ref"].as_str().is_some_and(|r| r.ends_with("FilePath")) || p["format"] == "path" {
        return "path".into();
    }
    let named = |t: &Value| match t.as_str() {
        Some("array") => format!("list of {}", type_of(&p["items"])),
        Some(t) => t.to_string(),
        None => "any".into(),
    };
    match &p["type"] {
        Value::Array(ts) => ts.iter().filter(|t| *t != "null").map(named).collect::<Vec<_>>().join(" or "),
        t => named(t),
    }
}

/// Text safe inside a Markdown table cell.
fn cell(text: &str) -> String {
    text.replace('|', "\\|").replace('\n', " ")
}
