pub mod config;
pub mod core;
pub mod emulation;
pub mod hand_input;
pub mod law;
pub mod limits;
pub mod monitor;
pub mod validate;
