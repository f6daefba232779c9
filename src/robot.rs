//! The robot file (contract section 2).
