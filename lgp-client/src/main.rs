//! `lgp`: the R-LGP command-line tool.
fn main() {}
