use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = cycomatch::cli::Cli::parse();
    match cycomatch::cli::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", cycomatch::error_chain(&e));
            std::process::ExitCode::FAILURE
        }
    }
}
