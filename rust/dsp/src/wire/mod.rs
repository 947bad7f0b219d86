pub mod layout;
pub mod ports;
