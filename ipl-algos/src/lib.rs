//! ipl-algos
