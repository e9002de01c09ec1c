//! Exit codes a scheduler can act on, and which failures mean which.
//!
//! | code | meaning | a scheduler should |
//! |---|---|---|
//! | 0 | every frame done or skipped | — |
//! | 2 | usage or scene error, missing input frames | not retry |
//! | 65 | bad input frames; the others were written | not retry |
//! | 69 | no usable Vulkan device, the assigned GPU is not here, or another Vulkan failure while shading | retry elsewhere |
//! | 74 | output I/O error | retry |
//! | 75 | transient device failure (device lost, out of device memory) | retry, with `--skip-existing` |
//! | 130 / 143 | SIGINT / SIGTERM; temporary files removed | — |

use illum::Error;

pub const BAD_INPUT: u8 = 65;
pub const NO_DEVICE: u8 = 69;
pub const OUTPUT_IO: u8 = 74;
pub const TRANSIENT: u8 = 75;

/// What one frame's failure means. Ordered: when several kinds happen in one run the
/// greatest decides the exit code, so any transient failure makes the run worth a
/// retry, which `--skip-existing` turns into finishing the rest.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Failure {
    BadInput,
    Output,
    /// The device failed in a way that is not known to pass (not lost, not out of
    /// memory): retry on another machine.
    Device,
    Transient,
}

impl Failure {
    pub fn code(self) -> u8 {
        match self {
            Failure::BadInput => BAD_INPUT,
            Failure::Output => OUTPUT_IO,
            Failure::Device => NO_DEVICE,
            Failure::Transient => TRANSIENT,
        }
    }

    /// Whether the device is likely unusable from now on, so no new frame is taken.
    pub fn stops_the_run(self) -> bool {
        matches!(self, Failure::Device | Failure::Transient)
    }
}

/// A failure while shading a frame that was read: the device's (lost, out of memory:
/// transient; any other Vulkan failure: the device) or the frame's (a channel the
/// scene needs is missing, a device limit is exceeded).
pub fn of_shading(e: &anyhow::Error) -> Failure {
    match e.downcast_ref::<Error>() {
        Some(ie) if ie.is_transient() => Failure::Transient,
        Some(Error::Vulkan { .. } | Error::NoMemoryType { .. }) => Failure::Device,
        _ => Failure::BadInput,
    }
}

/// Whether an error opening the backend means "no usable device here" (69). Opening
/// reads no user input, so every library error there is the machine's.
pub fn is_device_error(e: &anyhow::Error) -> bool {
    e.downcast_ref::<Error>().is_some()
}

/// The exit codes as `--help` shows them.
pub const HELP: &str = "Exit status (stable, for schedulers):\n  \
    0    every requested frame done or skipped\n  \
    2    usage or scene error, missing input frames (do not retry)\n  \
    65   one or more bad input frames; the others were written (do not retry)\n  \
    69   no usable Vulkan device, the assigned GPU not found, or another Vulkan\n       \
         failure while shading (retry elsewhere)\n  \
    74   output I/O error (retry)\n  \
    75   transient device failure: device lost, out of device memory (retry; a retry\n       \
         with --skip-existing finishes the rest)\n  \
    130  interrupted by SIGINT, 143 by SIGTERM; temporary files removed\n\
    When several happen in one run, the first of 75, 69, 74, 65.";
