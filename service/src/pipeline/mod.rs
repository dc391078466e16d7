//! The pure editing pipeline: arrays in, arrays out, no HTTP.
