pub mod bench;
pub mod driver;
pub mod lockstep;
pub mod realtime;
pub mod timing;
