use clap::Parser;

fn main() {
    let cli = ssac::cli::Cli::parse();
    if let Err(e) = ssac::cli::run(cli) {
        ssac::io::stderr_line(&format!("error: {e:#}"));
        std::process::exit(1);
    }
}
