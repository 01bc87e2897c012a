//! What a network's hidden and last layers put their outputs through.

/// What the last layer's output goes through.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputActivation {
    /// Nothing (critics, values, rewards).
    Identity,
    /// `tanh` (the actor's mean).
    Tanh,
}

/// What every hidden layer's output goes through.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HiddenActivation {
    /// `max(0, x)` (every network of the reference but PEBBLE's reward ensemble).
    Relu,
    /// `max(0, x) + slope·min(0, x)` (PEBBLE's reward ensemble, slope 0.01 as PyTorch's default).
    LeakyRelu(f32),
}
