//! ipl facade
