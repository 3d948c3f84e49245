//! `dogsync replay LOG --offline --json` (see `cli::replay`).

pub fn run(_args: &super::replay::Args) -> anyhow::Result<()> {
    anyhow::bail!(
        "replay --offline needs the synchronizer (src/sync), which is not in this build yet"
    )
}
