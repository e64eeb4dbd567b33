//! The one error type of the camera module.

/// Everything that can go wrong while rendering, reading back or encoding a camera frame.
///
/// Every failure of the GPU stack (no adapter, validation error, device lost, map failure)
/// and of the codec ends up here as a value; nothing in this module panics on them.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    /// An image, camera or encoder size that cannot be used (zero, too large, odd where the
    /// codec needs even).
    #[error("invalid image size {width}x{height}: {reason}")]
    InvalidSize {
        /// Requested width in pixels.
        width: u32,
        /// Requested height in pixels.
        height: u32,
        /// Why the size is rejected.
        reason: &'static str,
    },
    /// A camera model whose intrinsics or clip planes make no sense.
    #[error("invalid camera model: {0}")]
    InvalidModel(String),
    /// A scene that cannot be drawn (index out of range, not a triangle list, too large).
    #[error("invalid scene: {0}")]
    InvalidScene(String),
    /// Encoder settings out of range.
    #[error("invalid encoder settings: {0}")]
    InvalidSettings(String),
    /// An image whose size differs from the one the encoder (or a buffer) was built for.
    #[error(
        "image is {got_width}x{got_height} ({got_len} bytes) but {expected_width}x{expected_height} RGB8 was expected"
    )]
    SizeMismatch {
        /// Width the consumer was built for.
        expected_width: u32,
        /// Height the consumer was built for.
        expected_height: u32,
        /// Width of the image given.
        got_width: u32,
        /// Height of the image given.
        got_height: u32,
        /// Length of the image's data in bytes.
        got_len: usize,
    },
    /// No wgpu adapter at all: no GPU driver and no software Vulkan (lavapipe) either.
    #[error(
        "no graphics adapter found (no GPU and no software Vulkan; on Debian/Ubuntu install mesa-vulkan-drivers): {0}"
    )]
    NoAdapter(String),
    /// The adapter refused to create a device.
    #[error("could not create a device on adapter {adapter}: {reason}")]
    RequestDevice {
        /// Name of the adapter that refused.
        adapter: String,
        /// What wgpu said.
        reason: String,
    },
    /// The device reported a validation or out-of-memory error.
    #[error("GPU error: {0}")]
    Gpu(String),
    /// The device was lost (driver reset, device destroyed); the renderer must be rebuilt.
    #[error("GPU device lost: {0}")]
    DeviceLost(String),
    /// Waiting for the GPU failed or timed out.
    #[error("waiting for the GPU failed: {0}")]
    Poll(String),
    /// Mapping the read-back buffer failed.
    #[error("mapping the read-back buffer failed: {0}")]
    MapFailed(String),
    /// OpenH264 reported an error.
    #[error("H.264 encoder error: {0}")]
    Encoder(String),
    /// Writing a PNG failed.
    #[error("PNG write failed: {0}")]
    Png(String),
    /// File-system error (while writing a PNG).
    #[error("I/O error: {0}")]
    Io(#[from] std::io::Error),
}
