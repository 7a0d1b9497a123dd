fn main() -> std::process::ExitCode {
    backlash::cli::main()
}
