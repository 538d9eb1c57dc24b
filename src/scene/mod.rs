//! Scene files: the NeRF++ layout's 4x4 row-major text matrices ([`matrix_txt`]).

pub mod matrix_txt;
