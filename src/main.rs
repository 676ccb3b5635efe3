//! The `livehps` command line: one binary, one subcommand per job (see `livehps --help`).

use std::process::ExitCode;

fn main() -> ExitCode {
    livehps::cli::main()
}
