//! svseg-runtime: everything around the core that needs `std`: dataset readers, mesh and
//! report writers, synthetic labelled streams, evaluation, and the `svseg` command line.
