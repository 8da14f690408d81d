//! facegraph — under construction (see the workspace README).
#![deny(missing_docs)]
