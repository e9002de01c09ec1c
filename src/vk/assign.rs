//! The GPU a scheduler assigned, read from the environment, and device selectors by
//! identity (`uuid:…`, `pci:…`). Plain logic over [`DeviceInfo`]s, no Vulkan calls.
//!
//! Vulkan ignores `CUDA_VISIBLE_DEVICES` and its kin, so a worker that opened "the
//! best GPU" would share one card among every task of a node. Following the
//! assignment keeps one task per card, and failing when the assigned card is not
//! there keeps a misconfigured node from quietly shading on the CPU driver.

use super::device::DeviceInfo;

/// The variables read, in order: the ones runtimes honour come first, because under
/// device cgroups they are relative to the visible cards as Vulkan enumerates them,
/// while `SLURM_JOB_GPUS` holds node-wide indices.
pub const ASSIGNMENT_VARS: [&str; 3] = [
    "CUDA_VISIBLE_DEVICES",
    "ROCR_VISIBLE_DEVICES",
    "SLURM_JOB_GPUS",
];

/// A scheduler's assignment: the variable, its value, and the first card it names
/// (one process shades on one device).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Assignment {
    pub var: &'static str,
    pub value: String,
    pub entry: Entry,
}

/// One entry of an assignment list.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Entry {
    /// `GPU-<uuid>`: matched against Vulkan's `deviceUUID` (32 hex digits, lowercase).
    Uuid(String),
    /// An index among the node's real GPUs in PCI bus order.
    Index(usize),
    /// Anything else (`MIG-…`, a typo): never matches, so it is reported.
    Other(String),
}

impl std::fmt::Display for Assignment {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "{}={}", self.var, self.value)
    }
}

/// The assignment in the environment `get` reads, if any. Empty values and Slurm's
/// `NoDevFiles` assign nothing.
pub fn assignment_from(get: impl Fn(&str) -> Option<String>) -> Option<Assignment> {
    ASSIGNMENT_VARS.iter().find_map(|&var| {
        let value = get(var)?.trim().to_string();
        let first = value.split(',').next().unwrap_or("").trim().to_string();
        if first.is_empty() || value == "NoDevFiles" {
            return None;
        }
        let entry = if let Ok(i) = first.parse::<usize>() {
            Entry::Index(i)
        } else if let Some(u) = first.strip_prefix("GPU-").and_then(normalise_uuid) {
            Entry::Uuid(u)
        } else {
            Entry::Other(first)
        };
        Some(Assignment { var, value, entry })
    })
}

/// The assignment in this process's environment.
pub fn assignment() -> Option<Assignment> {
    assignment_from(|k| std::env::var(k).ok())
}

/// 32 hex digits, lowercase, from a UUID with or without dashes.
pub fn normalise_uuid(s: &str) -> Option<String> {
    let hex: String = s.chars().filter(|&c| c != '-').collect();
    (hex.len() == 32 && hex.chars().all(|c| c.is_ascii_hexdigit())).then(|| hex.to_lowercase())
}

/// `8-4-4-4-12` lowercase hex.
pub fn format_uuid(bytes: &[u8; 16]) -> String {
    let h: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
    format!(
        "{}-{}-{}-{}-{}",
        &h[..8],
        &h[8..12],
        &h[12..16],
        &h[16..20],
        &h[20..]
    )
}

/// A PCI address `domain:bus:device.function`, as `lspci -D` and `nvidia-smi` write it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct PciAddress {
    pub domain: u32,
    pub bus: u32,
    pub device: u32,
    pub function: u32,
}

impl std::fmt::Display for PciAddress {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(
            f,
            "{:04x}:{:02x}:{:02x}.{:x}",
            self.domain, self.bus, self.device, self.function
        )
    }
}

impl PciAddress {
    /// `dddd:bb:dd.f` or `bb:dd.f` (domain 0), hex. nvidia-smi's eight-digit domain
    /// (`00000000:01:00.0`) also parses.
    pub fn parse(s: &str) -> Option<PciAddress> {
        let (rest, function) = s.trim().rsplit_once('.')?;
        let parts: Vec<&str> = rest.split(':').collect();
        let (domain, bus, device) = match parts[..] {
            [d, b, v] => (d, b, v),
            [b, v] => ("0", b, v),
            _ => return None,
        };
        let hex = |t: &str| u32::from_str_radix(t, 16).ok();
        Some(PciAddress {
            domain: hex(domain)?,
            bus: hex(bus)?,
            device: hex(device)?,
            function: hex(function)?,
        })
    }
}

/// The device (index into `devices`) that a `uuid:…` or `pci:…` selector names;
/// `None` when `wanted` is not such a selector, `Some(Err)` when it names nothing.
pub fn by_identity(devices: &[DeviceInfo], wanted: &str) -> Option<Result<usize, String>> {
    let w = wanted.trim();
    if let Some(u) = strip_prefix_ci(w, "uuid:") {
        let u = strip_prefix_ci(u, "GPU-").unwrap_or(u);
        let Some(u) = normalise_uuid(u) else {
            return Some(Err(format!("`{wanted}`: a UUID has 32 hex digits")));
        };
        return Some(
            devices
                .iter()
                .position(|d| d.uuid.as_deref().and_then(normalise_uuid) == Some(u.clone()))
                .ok_or_else(|| format!("no device has UUID {u}")),
        );
    }
    if let Some(p) = strip_prefix_ci(w, "pci:") {
        let Some(p) = PciAddress::parse(p) else {
            return Some(Err(format!(
                "`{wanted}`: a PCI address is domain:bus:device.function, e.g. 0000:01:00.0"
            )));
        };
        return Some(
            devices
                .iter()
                .position(|d| d.pci.as_deref().and_then(PciAddress::parse) == Some(p))
                .ok_or_else(|| {
                    format!("no device is at PCI address {p} (devices without VK_EXT_pci_bus_info have none)")
                }),
        );
    }
    None
}

fn strip_prefix_ci<'a>(s: &'a str, prefix: &str) -> Option<&'a str> {
    (s.len() >= prefix.len() && s[..prefix.len()].eq_ignore_ascii_case(prefix))
        .then(|| &s[prefix.len()..])
}

/// The device `a` assigns, among `devices`. Index entries count real GPUs only (the
/// CPU driver is never a scheduler's card), in PCI bus order when every GPU reports
/// its address (the order of `CUDA_DEVICE_ORDER=PCI_BUS_ID` and of Slurm's NVML
/// autodetection), else in Vulkan's order.
pub fn resolve(a: &Assignment, devices: &[DeviceInfo]) -> Result<usize, String> {
    let usable = |d: &&DeviceInfo| d.compute && !d.is_lavapipe();
    let not_found = |what: String| {
        format!(
            "{a} assigns {what}, which no Vulkan device here is (is the GPU's Vulkan driver \
             installed?); not falling back to another device"
        )
    };
    match &a.entry {
        Entry::Uuid(u) => devices
            .iter()
            .filter(usable)
            .find(|d| d.uuid.as_deref().and_then(normalise_uuid).as_ref() == Some(u))
            .map(|d| d.index)
            .ok_or_else(|| not_found(format!("the GPU with UUID {u}"))),
        Entry::Index(i) => {
            let mut gpus: Vec<&DeviceInfo> = devices.iter().filter(usable).collect();
            let addr = |d: &DeviceInfo| d.pci.as_deref().and_then(PciAddress::parse);
            if gpus.iter().all(|d| addr(d).is_some()) {
                gpus.sort_by_key(|d| addr(d));
            }
            gpus.get(*i).map(|d| d.index).ok_or_else(|| {
                not_found(format!(
                    "GPU index {i} (this machine's Vulkan devices have {} real GPU(s))",
                    gpus.len()
                ))
            })
        }
        Entry::Other(e) => Err(not_found(format!(
            "`{e}`, which is neither an index nor GPU-<uuid>"
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vk::DeviceType;

    fn dev(index: usize, ty: DeviceType, uuid: &str, pci: Option<&str>) -> DeviceInfo {
        DeviceInfo {
            index,
            name: format!("dev{index}"),
            device_type: ty,
            driver: "d".into(),
            api_version: "1.3.0".into(),
            compute: true,
            uuid: Some(uuid.into()),
            pci: pci.map(Into::into),
        }
    }

    const U0: &str = "00112233-4455-6677-8899-aabbccddeeff";
    const U1: &str = "ffeeddcc-bbaa-9988-7766-554433221100";

    fn machine() -> Vec<DeviceInfo> {
        vec![
            dev(0, DeviceType::Cpu, U0, None),
            dev(1, DeviceType::DiscreteGpu, U1, Some("0000:41:00.0")),
            dev(2, DeviceType::DiscreteGpu, U0, Some("0000:01:00.0")),
        ]
    }

    fn env<'a>(vars: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |k| {
            vars.iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        }
    }

    #[test]
    fn the_first_variable_set_wins_and_only_its_first_entry_counts() {
        let a = assignment_from(env(&[
            ("SLURM_JOB_GPUS", "3"),
            ("CUDA_VISIBLE_DEVICES", "1,0"),
        ]))
        .unwrap();
        assert_eq!((a.var, a.entry), ("CUDA_VISIBLE_DEVICES", Entry::Index(1)));
        let a = assignment_from(env(&[("CUDA_VISIBLE_DEVICES", &format!("GPU-{U1}"))])).unwrap();
        assert_eq!(a.entry, Entry::Uuid(U1.replace('-', "")));
        assert!(assignment_from(env(&[("CUDA_VISIBLE_DEVICES", "")])).is_none());
        assert!(assignment_from(env(&[("CUDA_VISIBLE_DEVICES", "NoDevFiles")])).is_none());
        assert!(assignment_from(env(&[])).is_none());
        let a = assignment_from(env(&[("ROCR_VISIBLE_DEVICES", "MIG-x")])).unwrap();
        assert_eq!(a.entry, Entry::Other("MIG-x".into()));
    }

    #[test]
    fn assignments_resolve_to_real_gpus_only() {
        let m = machine();
        let a = |v: &str| assignment_from(env(&[("CUDA_VISIBLE_DEVICES", v)])).unwrap();
        // PCI order: bus 01 before bus 41.
        assert_eq!(resolve(&a("0"), &m), Ok(2));
        assert_eq!(resolve(&a("1"), &m), Ok(1));
        assert!(resolve(&a("2"), &m).unwrap_err().contains("2 real GPU(s)"));
        // U0 is also the CPU device's UUID here, and must not pick it.
        assert_eq!(resolve(&a(&format!("GPU-{U0}")), &m), Ok(2));
        let cpu_only = vec![dev(0, DeviceType::Cpu, U0, None)];
        let e = resolve(&a("0"), &cpu_only).unwrap_err();
        assert!(
            e.contains("CUDA_VISIBLE_DEVICES=0") && e.contains("not falling back"),
            "{e}"
        );
    }

    #[test]
    fn identity_selectors() {
        let m = machine();
        assert_eq!(by_identity(&m, &format!("uuid:{U1}")), Some(Ok(1)));
        assert_eq!(
            by_identity(&m, &format!("UUID:GPU-{}", U1.to_uppercase())),
            Some(Ok(1))
        );
        assert_eq!(by_identity(&m, "pci:01:00.0"), Some(Ok(2)));
        assert_eq!(by_identity(&m, "pci:00000000:41:00.0"), Some(Ok(1)));
        assert!(matches!(by_identity(&m, "pci:02:00.0"), Some(Err(_))));
        assert!(matches!(by_identity(&m, "uuid:1234"), Some(Err(_))));
        assert!(matches!(by_identity(&m, "pci:zz"), Some(Err(_))));
        assert_eq!(by_identity(&m, "lavapipe"), None);
        assert_eq!(
            format_uuid(&[0xab; 16]),
            "abababab-abab-abab-abab-abababababab"
        );
        assert_eq!(
            PciAddress::parse("0000:41:00.0").unwrap().to_string(),
            "0000:41:00.0"
        );
    }
}
