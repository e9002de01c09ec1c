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
    let text = if a.json {
        serde_json::to_string_pretty(&list)? + "\n"
    } else if list.is_empty() {
        "no Vulkan devices found (install mesa-vulkan-drivers for lavapipe)\n".into()
    } else {
        list.iter().map(|d| format!("{d}\n")).collect()
    };
    crate::common::out(&text)?;
    Ok(ExitCode::SUCCESS)
}
