//! Flight control: the geometric SE(3) tracking controller and the jets it
//! differentiates its reference attitude with.

pub mod geometric;
pub mod jet;
