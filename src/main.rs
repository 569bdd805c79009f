use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = cycomatch::cli::Cli::parse();
    match cycomatch::cli::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// The error and its causes joined by ": ", leaving out a cause whose text the message before
/// it already ends with: the library errors name their source in their own message
/// (`"mesh.off: No such file or directory"`), so `{:#}` would print it twice.
fn error_chain(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let part = cause.to_string();
        if !text.ends_with(&part) {
            if !text.is_empty() {
                text.push_str(": ");
            }
            text.push_str(&part);
        }
    }
    text
}
