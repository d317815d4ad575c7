use clap::{FromArgMatches, Parser};
use cssm::cli::{Cli, Command};

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let command = match cli.command {
        Some(c) => c,
        // No command: serve, with settings from the CSSM_* variables and the defaults.
        None => {
            let matches =
                <cssm::service::ServeArgs as clap::Args>::augment_args(clap::Command::new("cssm"))
                    .get_matches_from(["cssm"]);
            Command::Serve(
                cssm::service::ServeArgs::from_arg_matches(&matches).expect("defaults parse"),
            )
        }
    };
    let result = match &command {
        Command::Serve(a) => tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .thread_name("cssm-http")
            .build()
            .map_err(anyhow::Error::from)
            .and_then(|rt| rt.block_on(cssm::service::serve(a.clone()))),
        Command::Reconstruct(a) => cssm::cli::run_reconstruct(a),
        Command::Bench(a) => cssm::bench::run_bench(a),
        Command::Experiments(a) => cssm::experiments::run_experiments(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
