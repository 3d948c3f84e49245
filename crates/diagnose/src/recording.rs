//! The measured time series a diagnosis works on, in SI units, built from decoded frames.

use super::DiagnoseError;
use dogsync_can::wire::BenchFrame;
use dogsync_physics::params::rpm_to_rad_s;

/// A recording: 10 ms sensor samples and the commanded duty, times relative to the first frame.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// Sensor frame times (s).
    pub t: Vec<f64>,
    /// Input shaft speed (rad/s).
    pub w_is: Vec<f64>,
    /// Output shaft speed (rad/s).
    pub w_os: Vec<f64>,
    /// Chamber pressure [Pa, absolute]; None when no sensor was fitted (0xFFFF throughout).
    pub p: Option<Vec<f64>>,
    /// Clutch position (%) (100 = fully open).
    pub clutch_pct: Vec<f64>,
    /// Commanded solenoid duty changes (time, duty 0…1), first entry at or before the first sample.
    pub cmd: Vec<(f64, f64)>,
    /// Split position from GBX_STATUS (true = high split); None when no status frames were seen.
    pub split_high: Option<bool>,
    /// Sequencer state per sample from GBX_STATUS (current gear, shift phase), when present.
    pub status: Option<Vec<(i16, u8)>>,
    /// Absolute time of the first frame (s) (log time base).
    pub t0_abs: f64,
}

/// Builder that accepts decoded messages in time order.
#[derive(Debug, Default)]
pub struct RecordingBuilder {
    t: Vec<f64>,
    w_is: Vec<f64>,
    w_os: Vec<f64>,
    p: Vec<Option<f64>>,
    clutch: Vec<f64>,
    cmd: Vec<(f64, f64)>,
    split_high: Option<bool>,
    last_status: Option<(i16, u8)>,
    status: Vec<Option<(i16, u8)>>,
    t0: Option<f64>,
}

impl RecordingBuilder {
    fn rel(&mut self, t: f64) -> f64 {
        let t0 = *self.t0.get_or_insert(t);
        t - t0
    }
    /// GBX_SENSORS: speeds in rpm, pressure in kPa (None = 0xFFFF), clutch in %.
    pub fn sensors(
        &mut self,
        t_abs: f64,
        input_rpm: f64,
        output_rpm: f64,
        pressure_kpa: Option<f64>,
        clutch_pct: f64,
    ) {
        let t = self.rel(t_abs);
        self.t.push(t);
        self.w_is.push(rpm_to_rad_s(input_rpm));
        self.w_os.push(rpm_to_rad_s(output_rpm));
        self.p.push(pressure_kpa.map(|k| k * 1000.0));
        self.clutch.push(clutch_pct);
        self.status.push(self.last_status);
    }
    /// GW_CSB_CMD duty in %.
    pub fn command(&mut self, t_abs: f64, duty_pct: f64) {
        let t = self.rel(t_abs);
        let d = (duty_pct / 100.0).clamp(0.0, 1.0);
        match self.cmd.last() {
            Some(&(_, last)) if (last - d).abs() < 1e-9 => {}
            _ => self.cmd.push((t, d)),
        }
    }
    /// GBX_STATUS: split position (−1 low … +1 high), current gear, shift phase.
    pub fn status(&mut self, t_abs: f64, split_pos: f64, current_gear: i16, shift_phase: u8) {
        let _ = self.rel(t_abs);
        self.split_high = Some(split_pos > 0.0);
        self.last_status = Some((current_gear, shift_phase));
    }

    /// The recording, relative to its first sample (at least 50 GBX_SENSORS frames).
    pub fn finish(self, origin: &str) -> Result<Recording, DiagnoseError> {
        if self.t.len() < 50 {
            return Err(DiagnoseError::Empty {
                origin: origin.to_string(),
                frames: self.t.len(),
                need: 50,
            });
        }
        let n_p = self.p.iter().filter(|x| x.is_some()).count();
        // a sensor counts as fitted when most frames carry a value; missing frames are filled by the
        // neighbouring value (a dropped sample is not a pressure of zero)
        let p = if n_p * 2 > self.p.len() {
            let mut last = self.p.iter().flatten().next().copied().unwrap_or(0.0);
            Some(
                self.p
                    .iter()
                    .map(|x| {
                        if let Some(v) = x {
                            last = *v;
                        }
                        last
                    })
                    .collect(),
            )
        } else {
            None
        };
        let mut cmd = self.cmd;
        if cmd.is_empty() || cmd[0].0 > self.t[0] {
            // before the first command the valve is taken to be exhausting (its safe state)
            cmd.insert(0, (f64::NEG_INFINITY, 0.0));
        }
        let status = if self.status.iter().any(|s| s.is_some()) {
            Some(self.status.iter().map(|s| s.unwrap_or((0, 15))).collect())
        } else {
            None
        };
        Ok(Recording {
            t: self.t,
            w_is: self.w_is,
            w_os: self.w_os,
            p,
            clutch_pct: self.clutch,
            cmd,
            split_high: self.split_high,
            status,
            t0_abs: self.t0.unwrap_or(0.0),
        })
    }
}

/// What reading a log found besides the samples.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct LogStats {
    /// Lines read.
    pub lines: u64,
    /// Frames parsed.
    pub frames: u64,
    /// Malformed lines skipped by the candump reader.
    pub skipped_lines: u64,
    /// Frames dropped by the codec (wrong checksum, repeated counter, wrong length).
    pub dropped_frames: u64,
    /// Frames of messages the diagnosis does not use.
    pub other_frames: u64,
}

impl Recording {
    /// Build from bench frames in memory (same values the log carries).
    pub fn from_bench_frames(frames: &[BenchFrame]) -> Result<Recording, DiagnoseError> {
        let mut b = RecordingBuilder::default();
        for f in frames {
            match f {
                BenchFrame::Sensors {
                    t_s,
                    input_rpm,
                    output_rpm,
                    pressure_kpa,
                    clutch_pct,
                } => b.sensors(*t_s, *input_rpm, *output_rpm, *pressure_kpa, *clutch_pct),
                BenchFrame::Cmd { t_s, duty_pct } => b.command(*t_s, *duty_pct),
                BenchFrame::Status { t_s, split_high } => {
                    b.status(*t_s, if *split_high { 1.0 } else { -1.0 }, 0, 3)
                }
            }
        }
        b.finish("bench frames")
    }

    /// Read a `candump -l` log (or the screen form with time stamps) through the contract codec.
    pub fn from_candump<R: std::io::BufRead>(
        reader: R,
        origin: &str,
    ) -> Result<(Recording, LogStats), DiagnoseError> {
        use dogsync_can::candump::{ReadOptions, Reader};
        let mut rd = Reader::new(reader, ReadOptions::default());
        Self::from_records(&mut rd, |r| r.stats(), origin)
    }

    /// Read a log of any format (candump, ASC, BLF, MF4) through the contract codec.
    pub fn from_log(
        mut rd: dogsync_can::logfmt::Log,
        origin: &str,
    ) -> Result<(Recording, LogStats), DiagnoseError> {
        Self::from_records(&mut rd, |r| r.stats(), origin)
    }

    fn from_records<I, E>(
        rd: &mut I,
        read_stats: impl Fn(&I) -> dogsync_can::candump::ReadStats,
        origin: &str,
    ) -> Result<(Recording, LogStats), DiagnoseError>
    where
        I: Iterator<Item = Result<dogsync_can::candump::Record, E>>,
        E: Into<crate::ReadError>,
    {
        let mut codec = dogsync_can::Codec::contract();
        let ids = |c: &dogsync_can::Codec, n: &str| {
            c.message_id(n).map_err(|e| DiagnoseError::Read {
                path: origin.into(),
                source: e.into(),
            })
        };
        let (m_sens, m_stat, m_cmd) = (
            ids(&codec, "GBX_SENSORS")?,
            ids(&codec, "GBX_STATUS")?,
            ids(&codec, "GW_CSB_CMD")?,
        );
        let mut b = RecordingBuilder::default();
        let mut st = LogStats::default();
        for r in &mut *rd {
            let rec = r.map_err(|e| DiagnoseError::Read {
                path: origin.into(),
                source: e.into(),
            })?;
            st.frames += 1;
            let Some(t) = rec.t else {
                return Err(DiagnoseError::Read {
                    path: origin.into(),
                    source: crate::ReadError::NoTimeStamp { frame: st.frames },
                });
            };
            let t = t.as_secs_f64();
            let d = match codec.receive(&rec.frame) {
                Ok(d) => d,
                Err(dogsync_can::codec::CodecError::UnknownFrame { .. }) => {
                    st.other_frames += 1;
                    continue;
                }
                Err(e) => {
                    st.dropped_frames += 1;
                    tracing::debug!(error = %e, "Dropped a frame.");
                    continue;
                }
            };
            let v = |name: &str| d.get(name).flatten();
            if d.id == m_sens {
                let (Some(wi), Some(wo), Some(cl)) = (
                    v("InputShaftSpeed"),
                    v("OutputShaftSpeed"),
                    v("ClutchPosition"),
                ) else {
                    st.dropped_frames += 1;
                    continue;
                };
                let p = v("CsbChamberPressure").filter(|p| *p <= 3212.75);
                b.sensors(t, wi, wo, p, cl);
            } else if d.id == m_stat {
                if let (Some(sp), Some(g), Some(ph)) =
                    (v("SplitPosition"), v("CurrentGear"), v("ShiftPhase"))
                {
                    b.status(t, sp, g.round() as i16, ph.round() as u8);
                }
            } else if d.id == m_cmd {
                if let Some(duty) = v("CsbSolenoidDuty") {
                    b.command(t, duty);
                }
            } else {
                st.other_frames += 1;
            }
        }
        let rs = read_stats(rd);
        st.lines = rs.lines;
        st.skipped_lines = rs.skipped;
        if st.dropped_frames > 0 || st.skipped_lines > 0 {
            tracing::warn!(
                origin,
                dropped = st.dropped_frames,
                skipped = st.skipped_lines,
                "Some frames of the recording were unusable and are left out."
            );
        }
        Ok((b.finish(origin)?, st))
    }

    /// Read a log file of any format (found from its content); Vector/ASAM channel numbers
    /// named as `channels` says.
    pub fn load(path: &std::path::Path) -> Result<(Recording, LogStats), DiagnoseError> {
        Self::load_with(path, dogsync_can::logfmt::ChannelMap::default())
    }

    /// [`Recording::load`] with a channel map.
    pub fn load_with(
        path: &std::path::Path,
        channels: dogsync_can::logfmt::ChannelMap,
    ) -> Result<(Recording, LogStats), DiagnoseError> {
        let name = path.display().to_string();
        let opts = dogsync_can::logfmt::OpenOptions {
            channels,
            ..Default::default()
        };
        let log = dogsync_can::logfmt::open(path, &opts).map_err(|e| DiagnoseError::Read {
            path: name.clone(),
            source: e.into(),
        })?;
        Self::from_log(log, &name)
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }
    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }
    /// Commanded duty in force at time t.
    pub fn duty_at(&self, t: f64) -> f64 {
        let k = self.cmd.partition_point(|c| c.0 <= t);
        if k == 0 {
            self.cmd.first().map(|c| c.1).unwrap_or(0.0)
        } else {
            self.cmd[k - 1].1
        }
    }
    /// Duration covered by the sensor samples.
    pub fn duration_s(&self) -> f64 {
        self.t.last().copied().unwrap_or(0.0) - self.t.first().copied().unwrap_or(0.0)
    }
}
