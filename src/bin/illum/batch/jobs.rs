//! From the command line to the list of frames this process shades: the expanded
//! sequence or file list, its outputs, the shard, and what `--skip-existing` skips.
//! Every check here runs before the device is opened, so a bad invocation fails in
//! milliseconds and names everything wrong at once.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Result};

use illum::frames::{self, FrameSpec, Pattern};
use illum::io::{self, complete, FileIdentity};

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

/// Every frame of the invocation, not listed: a sequence stays a pattern and a frame
/// spec, so counting and sharding it costs nothing however long it is.
pub struct All {
    source: Source,
    output: Pattern,
}

enum Source {
    Frames { input: Pattern, spec: FrameSpec },
    List(Vec<PathBuf>),
}

impl All {
    /// Parses the inputs. Outputs that collide across frames are refused here when the
    /// output pattern does not vary with the frame (every frame would write one file);
    /// a file list, given in full on the command line, is checked whole.
    pub fn new(inputs: Inputs, output: &Pattern) -> Result<All> {
        let source = match inputs {
            Inputs::Sequence { pattern, frames } => {
                let input = Pattern::parse(pattern, false)?;
                if !input.has_frame() {
                    bail!("--input `{input}` has no frame token (#, @ or %04d)");
                }
                let spec = FrameSpec::parse(frames)?;
                Source::Frames { input, spec }
            }
            Inputs::List(files) => Source::List(files.to_vec()),
        };
        let all = All {
            source,
            output: output.clone(),
        };
        match &all.source {
            Source::Frames { .. } if all.len() > 1 => {
                let first_two = all.jobs(0..2)?;
                if first_two[0].output == first_two[1].output {
                    check_collisions(&first_two, None)?;
                }
            }
            Source::Frames { .. } => {}
            Source::List(_) => check_collisions(&all.jobs(0..all.len())?, None)?,
        }
        Ok(all)
    }

    /// The number of frames.
    pub fn len(&self) -> usize {
        match &self.source {
            Source::Frames { spec, .. } => spec.len(),
            Source::List(files) => files.len(),
        }
    }

    /// The jobs at positions `range`.
    pub fn jobs(&self, range: std::ops::Range<usize>) -> Result<Vec<Job>> {
        let start = range.start;
        match &self.source {
            Source::Frames { input, spec } => spec
                .frames(range)
                .enumerate()
                .map(|(k, f)| {
                    let path = input.path(Some(f), Path::new(""))?;
                    Ok(Job {
                        index: start + k,
                        frame: Some(f),
                        output: self.output.path(Some(f), &path)?,
                        input: path,
                    })
                })
                .collect(),
            Source::List(files) => files[range]
                .iter()
                .enumerate()
                .map(|(k, input)| {
                    Ok(Job {
                        index: start + k,
                        frame: None,
                        input: input.clone(),
                        output: self.output.path(None, input)?,
                    })
                })
                .collect(),
        }
    }

    /// Refuses, before any work, a shard whose outputs collide with each other, with
    /// any input of the shard (by file identity: links and `..` count), with an input
    /// of any other frame of the sequence (its resolved path read back through the
    /// input pattern, the frame tested against the spec), or with `others` (the
    /// scene's files); and an output name longer than its file system allows.
    pub fn check(&self, shard: &[Job], others: &[(&str, &Path)]) -> Result<()> {
        let sequence = match &self.source {
            Source::Frames { input, spec } => Some((resolved_pattern(input), spec)),
            Source::List(_) => None,
        };
        check_collisions(shard, Some(others))?;
        let Some((input, spec)) = sequence else {
            return Ok(());
        };
        for j in shard {
            let Ok(entry) = io::resolve_entry(&j.output) else {
                continue;
            };
            let Some(f) = entry.to_str().and_then(|e| input.frame_of(e)) else {
                continue;
            };
            if spec.contains(f) {
                bail!(
                    "{} would write {}, which is the input of frame {f} ({})",
                    j.name(),
                    j.output.display(),
                    input.path(Some(f), Path::new(""))?.display()
                );
            }
        }
        Ok(())
    }
}

/// The input pattern with its leading folder resolved as outputs are, so that an
/// output reached through a link to the input folder reads back as an input.
fn resolved_pattern(input: &Pattern) -> Pattern {
    input.rebased(|dir| {
        io::resolve_entry(&dir.join("f"))
            .ok()
            .and_then(|p| p.parent().map(Path::to_path_buf))
            .unwrap_or_else(|| dir.to_path_buf())
    })
}

/// Outputs that collide with each other or with an input (of these jobs, or of
/// `others` when given): an error naming both. Compared by file identity.
fn check_collisions(jobs: &[Job], others: Option<&[(&str, &Path)]>) -> Result<()> {
    let identity = |j: &Job, path: &Path| {
        FileIdentity::of(path).map_err(|e| anyhow::anyhow!("{}: {}: {e}", j.name(), path.display()))
    };
    let mut inputs: HashMap<FileIdentity, String> = HashMap::new();
    for (what, path) in others.unwrap_or_default() {
        if let Ok(id @ FileIdentity::Existing { .. }) = FileIdentity::of(path) {
            inputs.insert(id, format!("{what} {}", path.display()));
        }
    }
    for j in jobs {
        if let Ok(id @ FileIdentity::Existing { .. }) = FileIdentity::of(&j.input) {
            inputs.entry(id).or_insert_with(|| j.described());
        }
    }
    let mut outputs: HashMap<FileIdentity, &Job> = HashMap::new();
    for j in jobs {
        let key = identity(j, &j.output)?;
        if let Some(other) = inputs.get(&key) {
            bail!(
                "{} would write {}, which is the input of {other}",
                j.name(),
                j.output.display(),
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

/// The jobs of shard `task` of `chunk_size` frames, made for that shard alone.
pub fn shard(
    all: &All,
    chunk_size: usize,
    index: usize,
    source: String,
) -> Result<(Vec<Job>, Task)> {
    let range = frames::chunk(all.len(), chunk_size, index)
        .map_err(|e| anyhow::anyhow!("{e} ({source})"))?;
    let task = Task {
        index,
        count: frames::chunk_count(all.len(), chunk_size),
        source,
    };
    Ok((all.jobs(range)?, task))
}

/// Splits off the jobs whose output is done: a complete image of its format (PNG or
/// EXR, by the name) and of its input's size, both read from the headers alone (see
/// `illum::io::complete`). Anything else there is shaded again: an empty or cut file,
/// another size, a folder (which then fails as an output error). When the input is
/// gone its size cannot be read, and a complete image is taken as done.
pub fn split_existing(jobs: Vec<Job>) -> (Vec<Job>, Vec<Job>) {
    jobs.into_iter().partition(|j| {
        let Ok(format) = io::image_format(&j.output) else {
            return true;
        };
        !complete::is_complete(&j.output, format, complete::exr_size(&j.input))
    })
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
