//! Prints frames encoded by dogsync's codec for every contract message, one JSON object per line:
//! `{"line": "<candump -l line>", "message": "...", "values": {signal: value}}`. Used by
//! tests/cantools_check.py to check that cantools decodes our encoder's frames to the same values
//! and that the counter/checksum match the contract formula.
use dogsync_base::rng::Rng;
use dogsync_can::candump::format_line;
use dogsync_can::dbc::Role;
use dogsync_can::Codec;
use std::time::Duration;

fn main() {
    let mut codec = Codec::contract();
    let mut rng = Rng::new(2024);
    let names: Vec<String> = codec.messages().iter().map(|m| m.name.clone()).collect();
    let mut t = Duration::new(1_702_468_800, 0);
    for k in 0..40 {
        for name in &names {
            let m = codec.messages()[codec.message_id(name).unwrap().0 as usize].clone();
            let mut vals: Vec<(String, f64)> = Vec::new();
            for s in &m.signals {
                if s.role != Role::Plain {
                    continue;
                }
                let hi = if s.na_capable { s.mask - 1 } else { s.mask } as f64;
                let raw = match k {
                    0 => 0.0,
                    1 => hi,
                    _ => (rng.uniform() * (hi + 1.0)).floor(),
                };
                let v = s.scale.to_phys(raw);
                if v < s.min || v > s.max {
                    continue;
                }
                vals.push((s.name.clone(), v));
            }
            let pairs: Vec<(&str, f64)> = vals.iter().map(|(n, v)| (n.as_str(), *v)).collect();
            let f = codec.encode(name, &pairs).expect("values are in range");
            let mut line = Vec::new();
            format_line(t, "vcan0", &f, &mut line);
            let line = String::from_utf8(line).unwrap();
            let values: serde_json::Map<String, serde_json::Value> = vals
                .iter()
                .map(|(n, v)| (n.clone(), serde_json::json!(v)))
                .collect();
            println!(
                "{}",
                serde_json::json!({"line": line.trim_end(), "message": name, "values": values})
            );
            t += Duration::from_micros(1000);
        }
    }
}
