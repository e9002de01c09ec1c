//! The check every command makes before any work: no output on an input, no two
//! outputs on one file (by file identity, through `illum::io::Claims`).

use std::path::{Path, PathBuf};

use anyhow::Result;

use illum::io::Claims;

use crate::common::Inputs;

/// The claims of a command that reads `inputs`, with its outputs checked.
pub fn claims(inputs: &Inputs, outputs: &[(&str, Option<&PathBuf>)]) -> Result<Claims> {
    let mut files: Vec<(&str, &Path)> =
        vec![("--gbuffer", &inputs.gbuffer), ("--scene", &inputs.scene)];
    if let Some(l) = &inputs.lights {
        files.push(("--lights", l));
    }
    checked(&files, outputs)
}

/// Claims `inputs`, then each given output in order.
pub fn checked(inputs: &[(&str, &Path)], outputs: &[(&str, Option<&PathBuf>)]) -> Result<Claims> {
    let mut claims = Claims::new();
    for (what, path) in inputs {
        claims.input(what, path);
    }
    for (what, path) in outputs {
        if let Some(path) = path {
            // The library's error says it all; anyhow's chain would repeat its cause.
            claims
                .output(what, path)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
    }
    Ok(claims)
}
