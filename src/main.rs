//! The `terramem` command line: a thin layer over the library. Exit codes: 0 ok, 1 error,
//! 2 usage (clap), 3 finished but some input was skipped or lost.

mod cli;

use std::process::ExitCode;

fn main() -> ExitCode {
    // RustDDS logs every discovery step and, at shutdown, benign errors: quiet unless asked
    // for (TERRAMEM_LOG=rustdds=info)
    let filter = tracing_subscriber::EnvFilter::try_from_env("TERRAMEM_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn,rustdds=off,ros2_client=off"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    match cli::run() {
        Ok(code) => code,
        Err(err) => {
            if err.chain().any(|e| {
                e.downcast_ref::<std::io::Error>()
                    .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
            }) {
                return ExitCode::SUCCESS;
            }
            eprintln!("terramem: {err:#}");
            ExitCode::from(1)
        }
    }
}
