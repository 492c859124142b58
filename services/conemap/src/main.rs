//! `conemap`: the pipeline's launcher, and each of its services.

use clap::Parser;

fn main() -> anyhow::Result<std::process::ExitCode> {
    Ok(conemap::cli::main(conemap::cli::Cli::parse())?)
}
