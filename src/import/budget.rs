//! The memory budget of an import (`--memory SIZE`): sizes as people write
//! them, the default taken from the machine, and how much of the budget one
//! sort buffer may take.
//!
//! The budget bounds import's big buffers: the half-edge bucket being sorted,
//! the runs of the external sorts (vertex order, welding), and the arrays
//! indexed by vertex (weld map, boundary union-find) when they are held in
//! memory rather than in a mapped scratch file. On top of it come fixed
//! buffers of a few tens of MB (reader chunks, write buffers), and the pages
//! of memory-mapped files (the input, the store's arrays), which the kernel
//! can drop or write back at any time.

/// Smallest accepted `--memory`.
pub const MIN_MEMORY: u64 = 4 << 10;
/// The default never exceeds this: beyond it the external sort gains little
/// and a shared machine loses much.
pub const DEFAULT_MEMORY_CAP: u64 = 16 << 30;
/// The default is at least this much, if the machine reports less.
pub const DEFAULT_MEMORY_FLOOR: u64 = 256 << 20;
/// The default where the machine's memory cannot be read.
pub const DEFAULT_MEMORY_UNKNOWN: u64 = 2 << 30;

/// Parses a size: a number with an optional binary unit, `K`, `M`, `G`,
/// `T` (also `KB`, `KiB`, ... any case; all powers of 1024), or plain bytes:
/// `512M`, `4G`, `1.5G`, `1048576`.
pub fn parse_size(s: &str) -> Result<u64, String> {
    let t = s.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let unit = unit.trim().to_ascii_lowercase();
    let shift = match unit.as_str() {
        "" | "b" => 0,
        "k" | "kb" | "kib" => 10,
        "m" | "mb" | "mib" => 20,
        "g" | "gb" | "gib" => 30,
        "t" | "tb" | "tib" => 40,
        _ => {
            return Err(format!(
                "`{s}`: unknown unit `{unit}` (use K, M, G or T, or plain bytes)"
            ));
        }
    };
    let value: f64 = num
        .parse()
        .map_err(|_| format!("`{s}` is not a size (e.g. 512M, 4G, 1.5G or bytes)"))?;
    let bytes = value * (1u64 << shift) as f64;
    if !bytes.is_finite() || bytes >= u64::MAX as f64 {
        return Err(format!("`{s}` is too large"));
    }
    let bytes = bytes as u64;
    if bytes < MIN_MEMORY {
        return Err(format!("`{s}` is less than the smallest budget, 4K"));
    }
    Ok(bytes)
}

/// Half the memory this process may use (the machine's `MemTotal`, or a
/// smaller cgroup limit as set by cluster schedulers), within
/// [`DEFAULT_MEMORY_FLOOR`]..=[`DEFAULT_MEMORY_CAP`];
/// [`DEFAULT_MEMORY_UNKNOWN`] where neither can be read.
pub fn default_memory() -> u64 {
    let total = crate::store::meminfo_bytes("MemTotal");
    let limit = cgroup_limit();
    let usable = match (total, limit) {
        (Some(t), Some(l)) => t.min(l),
        (Some(t), None) => t,
        (None, Some(l)) => l,
        (None, None) => return DEFAULT_MEMORY_UNKNOWN,
    };
    (usable / 2).clamp(DEFAULT_MEMORY_FLOOR, DEFAULT_MEMORY_CAP)
}

/// The memory limit of this process's cgroup (v2 `memory.max`, or v1
/// `memory.limit_in_bytes`), if one is set.
fn cgroup_limit() -> Option<u64> {
    let read = |p: &str| -> Option<u64> {
        let t = std::fs::read_to_string(p).ok()?;
        // "max" (v2) or a huge number (v1) mean no limit.
        t.trim().parse().ok().filter(|&v: &u64| v < (1 << 60))
    };
    // Lines `ID:CONTROLLERS:PATH`; v2 has ID 0 and no controllers.
    let own = std::fs::read_to_string("/proc/self/cgroup").unwrap_or_default();
    let path_of = |pred: &dyn Fn(&str, &str) -> bool| {
        own.lines().find_map(|l| {
            let mut parts = l.splitn(3, ':');
            let (id, ctl, path) = (parts.next()?, parts.next()?, parts.next()?);
            pred(id, ctl).then(|| path.trim_end_matches('/').to_string())
        })
    };
    let v2 = path_of(&|id, ctl| id == "0" && ctl.is_empty())
        .map(|p| format!("/sys/fs/cgroup{p}/memory.max"));
    let v1 = path_of(&|_, ctl| ctl.split(',').any(|c| c == "memory"))
        .map(|p| format!("/sys/fs/cgroup/memory{p}/memory.limit_in_bytes"));
    v2.and_then(|p| read(&p))
        .or_else(|| v1.and_then(|p| read(&p)))
        .or_else(|| read("/sys/fs/cgroup/memory.max"))
        .or_else(|| read("/sys/fs/cgroup/memory/memory.limit_in_bytes"))
}

/// The budget, and what one buffer may take of it.
#[derive(Debug, Clone, Copy)]
pub(super) struct Budget {
    pub(super) bytes: u64,
}

impl Budget {
    pub(super) fn new(bytes: Option<u64>) -> Budget {
        Budget {
            bytes: bytes.unwrap_or_else(default_memory).max(MIN_MEMORY),
        }
    }

    /// Bytes one sort buffer may hold: half the budget (the rest is for up
    /// to two arrays indexed by vertex, see [`Budget::holds`], and the write
    /// buffers, see [`Budget::file_buffer`]).
    pub(super) fn sort_bytes(&self) -> u64 {
        self.bytes / 2
    }

    /// Items of `item_bytes` one sort buffer may hold (at least 16).
    pub(super) fn sort_items(&self, item_bytes: usize) -> usize {
        usize::try_from(self.sort_bytes() / item_bytes.max(1) as u64)
            .unwrap_or(usize::MAX)
            .max(16)
    }

    /// Whether an array of `bytes` may be held in memory next to a sort
    /// buffer and one other such array (else it is a mapped scratch file).
    pub(super) fn holds(&self, bytes: u64) -> bool {
        bytes <= self.bytes / 8
    }

    /// The write buffer of each of `files` files written at once.
    pub(super) fn file_buffer(&self, files: usize) -> usize {
        let share = self.bytes / 8 / files.max(1) as u64;
        share.clamp(4 << 10, 1 << 20) as usize
    }
}

/// `bytes` for people: `512.0 MiB`.
pub(super) fn human(bytes: u64) -> String {
    let units = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = bytes as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < units.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{bytes} B")
    } else {
        format!("{v:.1} {}", units[u])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_parse_as_documented() {
        assert_eq!(parse_size("512M"), Ok(512 << 20));
        assert_eq!(parse_size("4G"), Ok(4 << 30));
        assert_eq!(parse_size("1.5G"), Ok(3 << 29));
        assert_eq!(parse_size("1048576"), Ok(1 << 20));
        assert_eq!(parse_size(" 64 KiB "), Ok(64 << 10));
        assert_eq!(parse_size("2gb"), Ok(2 << 30));
        assert_eq!(parse_size("1T"), Ok(1 << 40));
        assert!(parse_size("12X").unwrap_err().contains("unit"));
        assert!(parse_size("").is_err());
        assert!(parse_size("G").is_err());
        assert!(parse_size("1.2.3M").is_err());
        assert!(parse_size("-1G").is_err());
        assert!(parse_size("100").unwrap_err().contains("smallest"));
        assert!(parse_size("1e30T").is_err());
    }

    #[test]
    fn the_default_is_within_its_bounds() {
        let d = default_memory();
        assert!((DEFAULT_MEMORY_FLOOR..=DEFAULT_MEMORY_CAP).contains(&d));
    }
}
