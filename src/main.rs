//! The `gra-repro` binary: all behaviour lives in the library; this only hands over.

/// mimalloc instead of glibc's allocator: the engine's work on a cached run is mostly small,
/// short-lived allocations (parsed TOML, JSON records, paths); see ARCHITECTURE.md.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> std::process::ExitCode {
    gra_repro::cli::main()
}
