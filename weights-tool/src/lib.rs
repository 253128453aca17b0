//! svseg-weights: turn a PyTorch `state_dict` of the reference Supervoxel-CNN
//! (`reference/svconv.py`, saved as safetensors or `.npz`) into svseg's postcard weights file,
//! and check a weights file against stored test vectors. The tensor names are listed in
//! `README.md`.

pub mod convert;
pub mod error;
pub mod tensors;
pub mod vectors;

pub use convert::{convert_state_dict, ConvertOptions};
pub use error::{Result, ToolError};
pub use tensors::{read_tensors, Tensor, TensorMap};
pub use vectors::{compare, read_vectors, Comparison, Vectors};
pub mod train;
