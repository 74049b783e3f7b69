//! The datapath IR (stub, being written).
/// Version of the `design.json` layout.
pub const FORMAT_VERSION: u32 = 1;
/// stub
pub struct Design;
/// stub
pub struct Coefficient;
/// stub
pub enum Operand {}
/// stub
pub struct Port;
/// stub
pub struct Register;
/// stub
pub struct Sum;
/// stub
pub enum Target {}
/// stub
pub struct Term;
