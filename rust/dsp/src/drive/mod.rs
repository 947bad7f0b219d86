pub mod cycle;
pub mod realtime;
pub mod lockstep;
pub mod bench;
pub mod timing;
