//! `pursuit`: the command-line tool. Every subcommand lives in `cmd/`; errors reach `main`
//! as `anyhow` chains and leave as one line on stderr with exit code 2.

// The subcommands' doc comments are their `--help` texts: `[deg]` is a unit, `<case>` a placeholder.
#![allow(rustdoc::broken_intra_doc_links, rustdoc::invalid_html_tags)]

mod cmd;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = cmd::Cli::parse();
    match cmd::run(cli) {
        Ok(code) => code,
        Err(e) => {
            // One line: the context chain joined, outermost first; a cause already spelled out
            // by the message above it (errors that print their source) is not repeated.
            let mut msg = String::new();
            for cause in e.chain().map(|c| c.to_string()) {
                if !msg.contains(&cause) {
                    if !msg.is_empty() {
                        msg.push_str(": ");
                    }
                    msg.push_str(&cause);
                }
            }
            eprintln!("error: {}", msg.replace('\n', " "));
            ExitCode::from(2)
        }
    }
}
