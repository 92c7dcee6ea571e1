//! `docs/cli.md` holds every command's `--help` as the program prints it: each block between
//! `<!-- help: CMD -->` and `<!-- end help -->` must equal `robocraft CMD --help`, and every
//! command must have one. `ROBOCRAFT_WRITE_DOCS=1 cargo test -p robocraft --test cli_docs`
//! rewrites the blocks instead of checking them.

mod common;
use common::{repo, robocraft};

/// The subcommands `robocraft --help` lists (all but `help`).
fn commands() -> Vec<String> {
    let out = robocraft(&["--help"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let list = text
        .split("Commands:")
        .nth(1)
        .and_then(|t| t.split("\n\n").next())
        .expect("a command list");
    list.lines()
        .filter_map(|l| l.split_whitespace().next())
        .filter(|c| *c != "help")
        .map(str::to_owned)
        .collect()
}

fn help_of(command: &str) -> String {
    let out = robocraft(&[command, "--help"]);
    assert!(out.status.success(), "{command} --help failed");
    String::from_utf8(out.stdout).unwrap().trim_end().to_owned()
}

#[test]
fn cli_reference_holds_every_commands_help() {
    let path = repo("docs/cli.md");
    let mut doc = std::fs::read_to_string(&path).expect("docs/cli.md");
    let write = std::env::var_os("ROBOCRAFT_WRITE_DOCS").is_some();
    let commands = commands();
    assert!(commands.len() >= 10, "{commands:?}");
    let mut stale = Vec::new();
    for command in &commands {
        let open = format!("<!-- help: {command} -->\n```text\n");
        let close = "\n```\n<!-- end help -->";
        let start = doc
            .find(&open)
            .unwrap_or_else(|| panic!("docs/cli.md has no `{open}` block for `{command}`"))
            + open.len();
        let end = start + doc[start..].find(close).expect("an end of the help block");
        let help = help_of(command);
        if doc[start..end] != help {
            stale.push(command.clone());
            doc.replace_range(start..end, &help);
        }
    }
    if write {
        std::fs::write(&path, doc).unwrap();
    } else {
        assert!(
            stale.is_empty(),
            "docs/cli.md's --help of {stale:?} differs from the program's; rerun with ROBOCRAFT_WRITE_DOCS=1"
        );
    }
}
