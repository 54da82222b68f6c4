//! irl-sitl
