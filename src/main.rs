use clap::Parser;

fn main() -> std::process::ExitCode {
    restore_default_sigpipe();
    let cli = cycomatch::cli::Cli::parse();
    match cycomatch::cli::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", cycomatch::error_chain(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// Lets a closed pipe end the program quietly, as it ends `ls` or `grep`: `cycomatch status
/// --json | head` would otherwise panic on its next line ("failed printing to stdout: Broken
/// pipe"), because the Rust runtime ignores SIGPIPE and `println!` panics on the error. Being
/// killed there is safe: nothing is printed to stdout while a blob is half-written, and the
/// store survives a kill at any point (its writes are atomic renames).
fn restore_default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called first thing in main, before any other thread exists; SIG_DFL is a valid
    // disposition for SIGPIPE.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}
