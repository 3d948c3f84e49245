//! Drives the SocketCAN `Bus` (`dogsync::can::bus::SocketCanBus`) from the command line, for the
//! vcan tests in the VM (tests/vcan/cases/20-socketcan-bus.sh and the latency case):
//!
//! - `vcan_bus send IFACE FILE`: send every frame of a candump file (any form) on IFACE, in order;
//! - `vcan_bus recv IFACE N`: receive N frames, print each as a candump log line with the bus's
//!   receive timestamp;
//! - `vcan_bus echo IN OUT [ID_HEX]`: forward every frame (or only 29-bit id ID_HEX) received on IN
//!   to OUT until SIGTERM/SIGINT (the Rust peer of tests/vcan/c/echo.c).
use anyhow::{bail, Context};
use dogsync::can::bus::{Bus, SocketCanBus};
use dogsync::can::candump;
use std::io::Write;

#[tokio::main(flavor = "current_thread")]
async fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, what: &str| {
        args.get(i)
            .cloned()
            .with_context(|| format!("missing {what}; usage: vcan_bus send IFACE FILE | recv IFACE N | echo IN OUT [ID_HEX]"))
    };
    match arg(0, "mode")?.as_str() {
        "send" => {
            let mut bus = SocketCanBus::open(&arg(1, "IFACE")?)?;
            let path = arg(2, "FILE")?;
            let text = std::fs::read_to_string(&path).with_context(|| format!("reading {path}"))?;
            let mut sent = 0;
            for (n, line) in text.lines().enumerate() {
                let rec = candump::parse_line(line).map_err(|e| anyhow::anyhow!("{path}:{}: {e}", n + 1))?;
                if let Some(rec) = rec {
                    bus.send(&rec.frame).await?;
                    sent += 1;
                }
            }
            eprintln!("vcan_bus: sent {sent} frames from {path}");
        }
        "recv" => {
            let iface = arg(1, "IFACE")?;
            let n: usize = arg(2, "N")?.parse().context("N must be a count")?;
            let mut bus = SocketCanBus::open(&iface)?;
            let mut out = std::io::stdout().lock();
            let mut line = Vec::with_capacity(64);
            for _ in 0..n {
                let r = bus.recv().await?;
                line.clear();
                candump::format_line(r.t, &iface, &r.frame, &mut line);
                out.write_all(&line)?;
                if line.last() != Some(&b'\n') {
                    out.write_all(b"\n")?;
                }
                out.flush()?;
            }
        }
        "echo" => {
            let (inp, outp) = (arg(1, "IN")?, arg(2, "OUT")?);
            let only = match args.get(3) {
                Some(h) => Some(u32::from_str_radix(h, 16).with_context(|| format!("bad ID_HEX {h}"))?),
                None => None,
            };
            let mut rx = SocketCanBus::open(&inp)?;
            let mut tx = SocketCanBus::open(&outp)?;
            let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
            let mut forwarded = 0u64;
            eprintln!("vcan_bus: forwarding {inp} -> {outp}");
            loop {
                tokio::select! {
                    r = rx.recv() => {
                        let r = r?;
                        if only.is_none_or(|id| r.frame.is_extended() && r.frame.id() == id) {
                            tx.send(&r.frame).await?;
                            forwarded += 1;
                        }
                    }
                    _ = term.recv() => break,
                    _ = tokio::signal::ctrl_c() => break,
                }
            }
            eprintln!("vcan_bus: forwarded {forwarded} frames");
        }
        other => bail!("unknown mode {other:?}; usage: vcan_bus send IFACE FILE | recv IFACE N | echo IN OUT [ID_HEX]"),
    }
    Ok(())
}
