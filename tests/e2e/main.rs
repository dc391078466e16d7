//! End-to-end tests on a real port.
