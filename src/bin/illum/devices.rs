//! `illum devices`: the Vulkan devices this machine has.

use std::process::ExitCode;

use anyhow::Result;

#[derive(clap::Args)]
pub struct Args {
    /// As JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> Result<ExitCode> {
    let list = illum::gpu::list_devices()?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&list)?);
    } else if list.is_empty() {
        println!("no Vulkan devices found (install mesa-vulkan-drivers for lavapipe)");
    } else {
        for d in list {
            println!("{d}");
        }
    }
    Ok(ExitCode::SUCCESS)
}
