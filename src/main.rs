use clap::Parser;

fn main() -> std::process::ExitCode {
    // A reader that stops early (`cycomatch status --json | head`) ends the command as it ends
    // other Unix tools, by SIGPIPE, instead of a panic in `println!` (Rust ignores SIGPIPE, so
    // the write fails with EPIPE). Stores stay consistent: every write is atomic, and a dead
    // process's claims and leases are taken over as after a kill.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of one signal, before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = cycomatch::cli::Cli::parse();
    match cycomatch::cli::run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", cycomatch::error_chain(&e));
            std::process::ExitCode::FAILURE
        }
    }
}
