//! The `illum` command line: a thin edge over the library. One file per command;
//! this one holds the schema's root and maps errors to exit codes.

mod batch;
mod bench;
mod common;
mod conform;
mod demo;
mod devices;
mod fatal;
mod guard;
mod interrupt;
mod report;
mod shade;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "illum",
    version,
    about = "Shade G-buffers with the classic illumination model on the GPU (Vulkan compute)",
    long_about = "Shade G-buffers with the classic illumination model on the GPU.\n\n\
        A G-buffer (per-pixel world normal, position and albedo, as an OpenEXR file in \
        Blender's multilayer naming) and a scene (eye, material, lights, as JSON) go in; \
        linear radiance comes out as EXR, or an sRGB PNG preview.\n\n\
        Start with `illum demo`, which needs no input files. `illum conform` checks that \
        this machine's Vulkan driver computes the model right.",
    after_help = "Examples:\n  \
        illum demo --out demo.png\n  \
        illum shade --gbuffer frame.exr --scene scene.json --out frame.png --stats stats.json\n  \
        illum conform --gbuffer frame.exr --scene scene.json --report report/\n  \
        illum devices\n\n\
        Exit status: 0 success, 1 conformance outside tolerance, 2 error, 130/143 \
        interrupted by SIGINT/SIGTERM (temporary files removed). `illum batch --help` \
        lists the codes batch gives schedulers."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Shade a G-buffer and write the image.
    Shade(shade::Args),
    /// Shade many frames with one scene: frames are read, shaded and written in
    /// parallel stages, with progress; a bad frame is reported and skipped.
    Batch(batch::Args),
    /// Compare the GPU with the f64 reference; exit 1 when outside the tolerance.
    Conform(conform::Args),
    /// Shade the embedded default scene (no input files needed).
    Demo(demo::Args),
    /// Time variants against each other and the f64 reference: error against run time.
    ///
    /// The default matrix (1080p and 4K, 1 to 4,096 lights, every variant, both
    /// backends, 5 repeats) takes hours on lavapipe; BENCHMARKS.md lists the subsets
    /// measured and their commands.
    Bench(bench::Args),
    /// List the Vulkan devices with their type and driver.
    Devices(devices::Args),
}

#[global_allocator]
static ALLOCATOR: fatal::Allocator = fatal::Allocator;

fn main() -> ExitCode {
    fatal::install_panic_hook();
    let cli = Cli::parse();
    interrupt::install();
    let result = match cli.command {
        Command::Shade(args) => shade::run(args),
        Command::Batch(args) => batch::run(args),
        Command::Conform(args) => conform::run(args),
        Command::Demo(args) => demo::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Devices(args) => devices::run(args),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            // Not eprintln!: an unwritable stderr must not turn exit 2 into a panic.
            use std::io::Write;
            let _ = writeln!(
                std::io::stderr(),
                "illum: error: {}",
                common::error_line(&e)
            );
            ExitCode::from(2)
        }
    }
}

#[cfg(test)]
mod tests {
    /// clap checks a command's definition only in builds with debug assertions, at
    /// parse time: three flattened structs called `Args` in `bench` gave one group id
    /// twice, which panicked there and went unseen in release builds. So the ids are
    /// checked here, in any build, and clap's own checks run where they exist.
    #[test]
    fn the_command_line_definition_is_consistent() {
        let cli = <super::Cli as clap::CommandFactory>::command();
        for command in cli.get_subcommands() {
            let mut seen = std::collections::HashSet::new();
            for group in command.get_groups() {
                let id = group.get_id().as_str();
                assert!(
                    seen.insert(id),
                    "{}: group id {id} twice",
                    command.get_name()
                );
            }
        }
        cli.debug_assert();
    }
}
