//! The gearbox I/O unit around the plant model, as every simulated I/O unit runs it (the plant
//! daemon's core and the closed loops over the CAN contract in [`crate::replay::closed_loop`]):
//! the plant advanced in time on the inputs the I/O unit applies, a GW_CSB_CMD turned into those
//! inputs, and the plant's outputs mapped onto GBX_SENSORS / GBX_STATUS.

use dogsync_can::wire::{CsbCmd, GbxSensors, GbxStatus};
use dogsync_physics::params::rad_s_to_rpm;
use dogsync_plant::{Plant, PlantInputs, PlantOutputs};

/// What the gearbox I/O unit reports of the plant's outputs (speeds in rpm, pressure in kPa,
/// none without a fitted sensor). The one mapping of every simulated I/O unit.
pub(crate) fn io_unit_sensors(o: &PlantOutputs) -> GbxSensors {
    GbxSensors {
        input_rpm: Some(rad_s_to_rpm(o.w_is_rad_s)),
        output_rpm: Some(rad_s_to_rpm(o.w_os_rad_s)),
        chamber_kpa: o.p_sensor_pa.map(|p| p * 1e-3),
        clutch_pct: Some(o.clutch_pos_pct),
    }
}

/// What the gearbox I/O unit reports of the plant's shift sequencer.
pub(crate) fn io_unit_status(o: &PlantOutputs) -> GbxStatus {
    GbxStatus {
        requested_gear: Some(o.requested_gear as i16),
        current_gear: Some(o.current_gear as i16),
        shift_phase: Some(o.phase.code()),
        split_shifting: Some(o.split_shifting),
        range_shifting: Some(o.range_shifting),
        main_position: Some(o.main_pos),
        split_position: Some(o.split_pos),
        range_position: Some(o.range_pos),
    }
}

/// The plant and what the I/O unit applies to it: advanced only forward in time, always on the
/// inputs applied at that moment.
pub struct IoUnit {
    plant: Plant,
    applied: PlantInputs,
    /// Plant time of the last step (s).
    t_s: Option<f64>,
    out: PlantOutputs,
}

impl IoUnit {
    /// `plant` at its initial state, not yet stepped, applying `applied`.
    pub fn new(plant: Plant, applied: PlantInputs) -> Self {
        IoUnit {
            plant,
            applied,
            t_s: None,
            out: PlantOutputs::default(),
        }
    }

    /// Advance the plant to `t_s` on the applied inputs. The new outputs, or None when `t_s` is not
    /// after the last step (the plant is not stepped then).
    pub fn advance(&mut self, t_s: f64) -> Option<&PlantOutputs> {
        if self.t_s.is_some_and(|tp| t_s <= tp) {
            return None;
        }
        self.t_s = Some(t_s);
        self.out = self.plant.step_s(t_s, &self.applied);
        Some(&self.out)
    }

    /// The plant's latest outputs (the defaults before the first step).
    pub fn outputs(&self) -> &PlantOutputs {
        &self.out
    }

    /// What the I/O unit applies now.
    pub fn applied(&self) -> PlantInputs {
        self.applied
    }

    /// Apply `inputs` from now on.
    pub fn apply(&mut self, inputs: PlantInputs) {
        self.applied = inputs;
    }

    /// Ask the plant's sequencer for `gear` from now on (duty and dog enable unchanged).
    pub fn request_gear(&mut self, gear: u8) {
        self.applied.requested_gear = gear;
    }

    /// The inputs a valid GW_CSB_CMD sets: its duty (0–100 % as 0–1) and dog enable (on only for
    /// 1), the requested gear unchanged.
    pub fn command_inputs(&self, c: &CsbCmd) -> PlantInputs {
        PlantInputs {
            duty: c.duty_pct / 100.0,
            dog_enable: c.dog_enable == 1,
            requested_gear: self.applied.requested_gear,
        }
    }

    /// The plant model.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }
}
