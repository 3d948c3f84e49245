//! The plant daemon: the truck side the gateway talks to (engine, shift console, gearbox I/O unit
//! around [`dogsync_plant::Plant`]) as a per-cycle core ([`core::PlantCore`], sans IO) and the tokio
//! cycle loop that drives it over any bus ([`cycle_loop`]).

pub mod core;
pub mod cycle_loop;
pub mod io_unit;
