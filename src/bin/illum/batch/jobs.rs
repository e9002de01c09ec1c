//! From the command line to the list of frames this process shades: the expanded
//! sequence or file list, its outputs, the shard, and what `--skip-existing` skips.
//! Every check here runs before the device is opened, so a bad invocation fails in
//! milliseconds and names everything wrong at once.

use std::collections::HashMap;
use std::path::{Component, Path, PathBuf};

use anyhow::{bail, Result};

use illum::frames::{self, Pattern};

/// One frame: its number (sequences only), where it is read and written.
#[derive(Clone, Debug)]
pub struct Job {
    /// Position in the whole expanded list (the same in every shard).
    pub index: usize,
    pub frame: Option<i64>,
    pub input: PathBuf,
    pub output: PathBuf,
}

impl Job {
    /// `frame 1001 (in/f.1001.exr)` or the input's path.
    pub fn described(&self) -> String {
        match self.frame {
            Some(f) => format!("frame {f} ({})", self.input.display()),
            None => self.input.display().to_string(),
        }
    }

    /// `frame 1001` or the input's path, for messages.
    pub fn name(&self) -> String {
        match self.frame {
            Some(f) => format!("frame {f}"),
            None => self.input.display().to_string(),
        }
    }
}

/// Where the inputs come from.
pub enum Inputs<'a> {
    Sequence { pattern: &'a str, frames: &'a str },
    List(&'a [PathBuf]),
}

/// Every frame of the invocation with its output; outputs that collide, or that would
/// overwrite an input, are an error naming both frames.
pub fn expand(inputs: Inputs, output: &Pattern) -> Result<Vec<Job>> {
    let mut jobs = Vec::new();
    match inputs {
        Inputs::Sequence { pattern, frames } => {
            let pattern = Pattern::parse(pattern, false)?;
            if !pattern.has_frame() {
                bail!("--input `{pattern}` has no frame token (#, @ or %04d)");
            }
            for (index, f) in frames::parse_frames(frames)?.into_iter().enumerate() {
                let input = pattern.path(Some(f), Path::new(""))?;
                let output = output.path(Some(f), &input)?;
                jobs.push(Job {
                    index,
                    frame: Some(f),
                    input,
                    output,
                });
            }
        }
        Inputs::List(files) => {
            for (index, input) in files.iter().enumerate() {
                jobs.push(Job {
                    index,
                    frame: None,
                    input: input.clone(),
                    output: output.path(None, input)?,
                });
            }
        }
    }
    check_collisions(&jobs)?;
    Ok(jobs)
}

fn check_collisions(jobs: &[Job]) -> Result<()> {
    let inputs: HashMap<PathBuf, &Job> = jobs.iter().map(|j| (normal(&j.input), j)).collect();
    let mut outputs: HashMap<PathBuf, &Job> = HashMap::new();
    for j in jobs {
        let key = normal(&j.output);
        if let Some(other) = inputs.get(&key) {
            bail!(
                "{} would write {}, which is the input of {}",
                j.name(),
                j.output.display(),
                other.name()
            );
        }
        if let Some(first) = outputs.insert(key, j) {
            bail!(
                "{} and {} would both write {}; use {{stem}} or a frame token in --output, \
                 or one --out-dir per input folder",
                first.described(),
                j.described(),
                j.output.display()
            );
        }
    }
    Ok(())
}

/// An absolute path with `.` and `..` resolved by their text, so that `a/../f.exr` and
/// `./f.exr` collide. Symbolic links are not followed: the outputs may not exist yet.
fn normal(path: &Path) -> PathBuf {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut out = PathBuf::new();
    for c in absolute.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                out.pop();
            }
            other => out.push(other),
        }
    }
    out
}

/// The variables `--task-index auto` reads, in order.
pub const TASK_INDEX_VARS: [&str; 3] = [
    "ILLUM_TASK_INDEX",
    "SLURM_ARRAY_TASK_ID",
    "JOB_COMPLETION_INDEX",
];

/// A shard: its index, the number of shards, and where the index came from.
#[derive(Clone, Debug)]
pub struct Task {
    pub index: usize,
    pub count: usize,
    /// `--task-index`, or the environment variable `auto` read.
    pub source: String,
}

/// The task index `--task-index` gives: a number, or `auto`.
pub fn task_index(arg: &str) -> Result<(usize, String)> {
    if arg != "auto" {
        return match arg.parse::<usize>() {
            Ok(i) => Ok((i, "--task-index".into())),
            Err(_) => bail!("--task-index must be a number ≥ 0 or `auto`, got `{arg}`"),
        };
    }
    for var in TASK_INDEX_VARS {
        if let Ok(v) = std::env::var(var) {
            return match v.trim().parse::<usize>() {
                Ok(i) => Ok((i, format!("{var}={i}"))),
                Err(_) => bail!("--task-index auto: {var} is `{v}`, not a number ≥ 0"),
            };
        }
    }
    bail!(
        "--task-index auto: none of {} is set (run under a job array, or give the index)",
        TASK_INDEX_VARS.join(", ")
    )
}

/// The jobs of shard `task` of `chunk_size` frames.
pub fn shard(
    jobs: Vec<Job>,
    chunk_size: usize,
    index: usize,
    source: String,
) -> Result<(Vec<Job>, Task)> {
    let range = frames::chunk(jobs.len(), chunk_size, index)
        .map_err(|e| anyhow::anyhow!("{e} ({source})"))?;
    let task = Task {
        index,
        count: frames::chunk_count(jobs.len(), chunk_size),
        source,
    };
    Ok((jobs[range].to_vec(), task))
}

/// Splits off the jobs whose output exists. Outputs are only ever renamed into place
/// once complete, so one that exists is complete.
pub fn split_existing(jobs: Vec<Job>) -> (Vec<Job>, Vec<Job>) {
    jobs.into_iter().partition(|j| !j.output.exists())
}

/// One error naming every missing input, before any work.
pub fn check_inputs(jobs: &[Job]) -> Result<()> {
    let missing: Vec<&Job> = jobs.iter().filter(|j| !j.input.is_file()).collect();
    if missing.is_empty() {
        return Ok(());
    }
    const SHOWN: usize = 20;
    let mut names: Vec<String> = missing
        .iter()
        .take(SHOWN)
        .map(|j| match j.frame {
            Some(f) => format!("{} (frame {f})", j.input.display()),
            None => j.input.display().to_string(),
        })
        .collect();
    if missing.len() > SHOWN {
        names.push(format!("and {} more", missing.len() - SHOWN));
    }
    bail!(
        "{} of {} input frame(s) missing: {}",
        missing.len(),
        jobs.len(),
        names.join(", ")
    )
}
