use clap::Parser;

fn main() {
    let cli = ssac::cli::Cli::parse();
    if let Err(e) = ssac::cli::run(cli) {
        // A run stopped by Ctrl-C or SIGTERM exits as the signal would have (130, 143).
        if let Some(stop) = e.downcast_ref::<ssac::algo::run::Interrupted>() {
            ssac::io::stderr_line(&stop.to_string());
            std::process::exit(stop.exit_code());
        }
        if let Some(stop) = e.downcast_ref::<ssac::algo::run::Stopped>() {
            ssac::io::stderr_line(&stop.to_string());
            std::process::exit(stop.exit_code());
        }
        ssac::io::stderr_line(&format!("error: {e:#}"));
        std::process::exit(1);
    }
}
