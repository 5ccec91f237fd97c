//! Properties of rendered images against analytic references.

mod common;

mod clipping;
mod culling;
mod depth;
mod errors;
mod rgb;
mod robustness;
mod roi;
