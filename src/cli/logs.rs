//! Opening CAN logs for the commands: candump, Vector ASC/BLF or ASAM MF4, the format found from
//! the content; Vector/ASAM channel numbers mapped to interface names by `--channel N=IFACE`.

use anyhow::Context;
use dogsync_can::logfmt::{self, ChannelMap, Log, OpenOptions};
use std::path::Path;

/// `--channel 1=can0 --channel 2=can1` or `--channel 1=can0,2=can1`.
pub fn channel_map(specs: &[String]) -> anyhow::Result<ChannelMap> {
    let mut m = ChannelMap::default();
    for s in specs {
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            m.add_spec(part).with_context(|| format!("--channel {s}"))?;
        }
    }
    Ok(m)
}

/// Open a log of any format for reading.
pub fn open(
    path: &Path,
    strict: bool,
    max_line: usize,
    channels: &[String],
) -> anyhow::Result<Log> {
    let opts = OpenOptions {
        strict,
        max_line,
        channels: channel_map(channels)?,
    };
    logfmt::open(path, &opts).with_context(|| format!("opening {}", path.display()))
}
