//! Hidden `dogsync cansock-echo`: exercises the SocketCAN [`Bus`] on a real (v)can interface, for
//! the VM harness (this machine's kernel has no CAN).
//!
//! - `roundtrip IFACE [--count N]`: two `SocketCanBus` endpoints on IFACE; A sends a fixed mix of
//!   frames (11/29-bit, 0–8 bytes, RTR), B must receive each unchanged and send it back, A must
//!   receive the echo. Prints `cansock-echo: N/N frames round-tripped …` and the round-trip
//!   latency; exits non-zero on any mismatch or a 1 s timeout.
//! - `forward IN OUT [--id HEX]`: like `tests/vcan/c/echo.c` — read every frame on IN (only 29-bit
//!   id HEX when given) and write it unchanged to OUT, forever. For the latency comparison.
//!   `--variant` picks the loop, to locate where a tokio forwarder's latency goes (VM case
//!   70-latency runs them side by side with the C loop): `tokio` (current-thread runtime, the Bus,
//!   kernel timestamps; the default and what the daemons do), `tokio-nots` (same without kernel
//!   timestamps: plain read instead of recvmsg with a cmsg), `tokio-io` (runtime with the I/O driver
//!   only, no timer), `tokio-multi` (multi-thread runtime, 1 worker), `blocking` (socketcan's
//!   blocking socket, no runtime: Rust with the C loop's syscalls).

use anyhow::{bail, Context};
use dogsync_can::bus::{Bus, SocketCanBus};
use dogsync_can::frame::Frame;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    mode: Mode,
}

#[derive(clap::Subcommand, Debug)]
enum Mode {
    /// Round-trip a mix of frames between two sockets on one interface.
    Roundtrip {
        iface: String,
        #[arg(long, default_value_t = 200)]
        count: usize,
    },
    /// Forward every frame from IN to OUT unchanged (the Rust twin of tests/vcan/c/echo.c).
    Forward {
        input: String,
        output: String,
        /// Only this 29-bit identifier (hex).
        #[arg(long)]
        id: Option<String>,
        /// Which loop forwards (see the module docs).
        #[arg(long, value_enum, default_value_t = Variant::Tokio)]
        variant: Variant,
    },
}

/// The forwarding loops compared by the VM latency case.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Variant {
    Tokio,
    TokioNots,
    TokioIo,
    TokioMulti,
    Blocking,
}

/// The frame mix: i-th test frame.
fn test_frame(i: usize) -> Frame {
    let len = i % 9;
    let data: Vec<u8> = (0..len).map(|k| (i * 31 + k * 7) as u8).collect();
    let r = match i % 4 {
        0 => Frame::new_standard((i as u32 * 13) & 0x7FF, &data),
        1 | 2 => Frame::new_extended((0x0CFF_1000 + i as u32 * 0x101) & 0x1FFF_FFFF, &data),
        _ => Frame::new_remote((i as u32) & 0x7FF, i % 8 == 3, (i % 9) as u8),
    };
    r.expect("test frames are valid")
}

async fn recv_timeout(bus: &mut SocketCanBus, what: &str) -> anyhow::Result<Frame> {
    match tokio::time::timeout(Duration::from_secs(1), bus.recv()).await {
        Ok(r) => Ok(r.with_context(|| format!("receiving {what}"))?.frame),
        Err(_) => bail!("timed out after 1 s waiting for {what}"),
    }
}

async fn roundtrip(iface: &str, count: usize) -> anyhow::Result<()> {
    let mut a = SocketCanBus::open(iface).context("opening endpoint A")?;
    let mut b = SocketCanBus::open(iface).context("opening endpoint B")?;
    let mut bad = 0usize;
    let mut rtt: Vec<f64> = Vec::with_capacity(count);
    for i in 0..count {
        let f = test_frame(i);
        let t0 = Instant::now();
        a.send(&f)
            .await
            .with_context(|| format!("A sending frame {i}"))?;
        let got = recv_timeout(&mut b, &format!("frame {i} at B")).await?;
        if got != f {
            bad += 1;
            eprintln!("cansock-echo: frame {i}: sent {f:?}, B received {got:?}");
        }
        b.send(&got)
            .await
            .with_context(|| format!("B echoing frame {i}"))?;
        let back = recv_timeout(&mut a, &format!("echo of frame {i} at A")).await?;
        rtt.push(t0.elapsed().as_secs_f64() * 1e6);
        if back != f {
            bad += 1;
            eprintln!("cansock-echo: frame {i}: sent {f:?}, A received echo {back:?}");
        }
    }
    rtt.sort_by(|x, y| x.total_cmp(y));
    let q = |p: f64| {
        rtt.get(((rtt.len() as f64 - 1.0) * p).round() as usize)
            .copied()
            .unwrap_or(0.0)
    };
    println!(
        "cansock-echo: {}/{count} frames round-tripped through SocketCanBus on {iface} (A->B->A); rtt median {:.1} us, p99 {:.1} us",
        count - bad.min(count),
        q(0.5),
        q(0.99)
    );
    if bad > 0 {
        bail!("{bad} mismatches");
    }
    Ok(())
}

async fn forward(
    input: &str,
    output: &str,
    id: Option<u32>,
    timestamps: bool,
) -> anyhow::Result<()> {
    let mut rx = SocketCanBus::open(input).with_context(|| format!("opening {input}"))?;
    if !timestamps {
        rx.disable_kernel_timestamps()?;
    }
    let mut tx = SocketCanBus::open(output).with_context(|| format!("opening {output}"))?;
    tx.drop_all_rx()?;
    if let Some(id) = id {
        rx.filter_extended_ids(&[id])?;
    }
    eprintln!("cansock-echo: forwarding {input} -> {output}");
    loop {
        let r = match rx.recv().await {
            Err(dogsync_can::bus::BusError::QueueOverflow { lost, .. }) => {
                eprintln!("cansock-echo: the kernel dropped {lost} frames on {input} (receive queue full)");
                continue;
            }
            r => r?,
        };
        tx.send(&r.frame).await?;
    }
}

/// The C loop's syscalls from Rust: blocking read, blocking write, no runtime.
fn forward_blocking(input: &str, output: &str, id: Option<u32>) -> anyhow::Result<()> {
    use socketcan::{CanFilter, Socket, SocketOptions};
    let rx = socketcan::CanSocket::open(input).with_context(|| format!("opening {input}"))?;
    let tx = socketcan::CanSocket::open(output).with_context(|| format!("opening {output}"))?;
    tx.set_filter_drop_all()?;
    if let Some(id) = id {
        rx.set_filters(&[CanFilter::new(
            id | 0x8000_0000,
            0x1FFF_FFFF | 0x8000_0000 | 0x4000_0000,
        )])?;
    }
    eprintln!("cansock-echo: forwarding {input} -> {output} (blocking)");
    loop {
        let f = rx
            .read_frame()
            .with_context(|| format!("reading {input}"))?;
        tx.write_frame(&f)
            .with_context(|| format!("writing {output}"))?;
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.mode {
        Mode::Roundtrip { iface, count } => tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?
            .block_on(roundtrip(&iface, count)),
        Mode::Forward {
            input,
            output,
            id,
            variant,
        } => {
            let id = match id {
                Some(h) => Some(
                    u32::from_str_radix(h.trim_start_matches("0x"), 16)
                        .with_context(|| format!("--id {h} is not hexadecimal"))?,
                ),
                None => None,
            };
            let rt = match variant {
                Variant::Blocking => return forward_blocking(&input, &output, id),
                Variant::Tokio | Variant::TokioNots => {
                    tokio::runtime::Builder::new_current_thread()
                        .enable_all()
                        .build()?
                }
                Variant::TokioIo => tokio::runtime::Builder::new_current_thread()
                    .enable_io()
                    .build()?,
                Variant::TokioMulti => tokio::runtime::Builder::new_multi_thread()
                    .worker_threads(1)
                    .enable_all()
                    .build()?,
            };
            rt.block_on(forward(&input, &output, id, variant != Variant::TokioNots))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_mix_covers_kinds_and_lengths() {
        let fs: Vec<Frame> = (0..36).map(test_frame).collect();
        assert!(fs.iter().any(|f| f.is_rtr() && f.is_extended()));
        assert!(fs.iter().any(|f| f.is_rtr() && !f.is_extended()));
        assert!(fs.iter().any(|f| !f.is_extended() && f.is_data()));
        for n in 0..=8 {
            assert!(fs.iter().any(|f| f.is_data() && f.len() == n), "length {n}");
        }
    }
}
