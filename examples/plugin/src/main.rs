//! `ipl` with the Mean-Q backend registered: every subcommand of the shipped program, and
//! `[method.backend] name = "meanq"` in configs.

use ipl_plugin_example as _; // links the crate, and with it its `#[typetag::serde]` registration

fn main() -> std::process::ExitCode {
    ipl::experiment::command::main()
}
