pub mod host;
pub mod layout;
pub mod ports;
