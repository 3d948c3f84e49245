//! Writes a rotated `candump -l` recording with dogsync's writer: `write_candump DIR MAX_BYTES`
//! creates DIR/rec.log, DIR/rec.1.log, … and prints one JSON object per frame written (time, iface,
//! id, kind, data) so tests/candump_compat.py can check the files in python-can and canplayer syntax.
use dogsync_can::candump::Writer;
use dogsync_can::Frame;
use std::time::Duration;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let dir = std::path::Path::new(&args[1]);
    let max: u64 = args[2].parse().expect("MAX_BYTES");
    let mut w = Writer::create(&dir.join("rec.log"), Some(max)).expect("create");
    let mut t = Duration::new(1_702_468_800, 10_000_000);
    for i in 0..300u32 {
        let len = (i % 9) as usize;
        let data: Vec<u8> = (0..len).map(|k| (i as usize * 37 + k * 11) as u8).collect();
        let (f, kind) = match i % 6 {
            0 => (Frame::new_standard(i & 0x7FF, &data).unwrap(), "std"),
            1 | 2 => (Frame::new_extended(0x0CFF1080 + i, &data).unwrap(), "ext"),
            3 => (
                Frame::new_remote(i & 0x7FF, i % 2 == 0, (i % 9) as u8).unwrap(),
                "rtr",
            ),
            4 => {
                let fd: Vec<u8> = (0..[12usize, 16, 64, 8][(i / 6 % 4) as usize])
                    .map(|k| k as u8)
                    .collect();
                (
                    Frame::new_fd(0x18FF2103, true, &fd, i % 4 == 0, false).unwrap(),
                    "fd",
                )
            }
            // Bus error (0x80) + controller problem (0x04): python-can only recognises error frames
            // whose class includes CAN_ERR_BUSERROR.
            _ => (
                Frame::new_error(0x84, &[0, 4, 0, 0, 0, 0, 0, 0]).unwrap(),
                "err",
            ),
        };
        let iface = if i % 2 == 0 { "vcan0" } else { "vcan1" };
        w.write(t, iface, &f).expect("write");
        let hex: String = f.data().iter().map(|b| format!("{b:02X}")).collect();
        println!(
            "{}",
            serde_json::json!({
                "t": format!("{}.{:06}", t.as_secs(), t.subsec_micros()),
                "iface": iface, "id": f.id(), "extended": f.is_extended(), "kind": kind,
                "dlc": f.dlc(), "data": hex, "brs": f.brs(),
            })
        );
        t += Duration::from_micros(1234);
    }
    w.flush().expect("flush");
    for p in w.files() {
        eprintln!("{}", p.display());
    }
}
