//! # See a run
//!
//! `preshape-view` reads the wire of a domain like any monitor and sends what it reads to
//! Foxglove: into an MCAP file (`--record`), live over Foxglove's WebSocket protocol
//! (`--serve`), or both. [`record`] says which topics carry what; [`scene`] builds the 3D view
//! (frame tree and scene entities) from the joint states and the shared hand model; [`wire`]
//! keeps the daemons' own messages as their bytes.
//!
//! `preshape-replay` plays a recording's states into a planner as a bridge would and compares
//! the planner's commands with the recorded ones ([`replay`]): the planner's time is the state
//! stamps' time, so a run is a function of its inputs and any recording becomes a regression
//! test.

pub mod record;
pub mod replay;
pub mod scene;
pub mod wire;
