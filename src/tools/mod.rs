pub mod bench;
pub mod child;
pub mod demo;
pub mod report;
pub mod scenario;
pub mod send;
pub mod sim;
pub mod stats;
