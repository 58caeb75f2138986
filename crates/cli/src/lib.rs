//! The library half of the `slipmap` command line: the sample-table CSV reader
//! (docs/DATASETS.md), shared by the binary's `eval`, `train`, `predict` and `prequential` and by
//! the fuzz targets (crates/fuzzing).

pub mod table;
