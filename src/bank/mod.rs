//! The exemplar bank (under construction).

pub mod fcm;
mod fcm_params;
