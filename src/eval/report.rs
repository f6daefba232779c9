//! Error tables (filled by the bank issue).
