//! The vehicle's video congestion control, sans-IO.
//!
//! A radio link is slow as well as late, and the camera's video is nearly all
//! of what the vehicle sends. If the video offers the link more than it
//! delivers, the surplus waits in the link's queue (a modem's buffer, the
//! relay's queue, the kernel's socket buffers) and every state behind it waits
//! too: the loop delay grows without bound. So the video adapts:
//!
//! - [`Pacer`]: each encoded frame is cut into parts and sent at a pacing rate
//!   a little above the estimated capacity, never in one burst, so the
//!   bottleneck holds at most a few parts of video in front of a state and a
//!   key frame spreads over its own time instead of a queue spike. A frame
//!   that would wait behind a backlog is not made at all (frames are dropped
//!   before they enter a queue).
//! - [`Controller`]: the station reports when each part arrived
//!   (`VideoReport`, about every 50 ms). Parts sent at the pacing rate that
//!   arrive further apart than they were sent have met the bottleneck: their
//!   spacing on arrival, summed over a report (one pair is as noisy as the
//!   path's jitter; and most of its pairs spread, not one a host's stall
//!   spread) and counting the state and guidance sent between them, is
//!   the link's rate (packet-train dispersion, as in capacity estimation and
//!   BBR's delivery rate); the estimate follows it smoothly, and at once when
//!   two reports in a row fall far below (one alone may be a spike of the
//!   path's delay). Parts that arrive as they were sent say the link is at
//!   least that fast, and the estimate grows (at most 1.5 times a second). The
//!   queueing delay, the one-way delay above its minimum over 3 s (LEDBAT's
//!   base delay, RFC 6817; SCReAM's queue delay, RFC 8298), sizes the pause
//!   that lets a standing queue drain after the link slowed down; a queue
//!   that does not empty in the gap between two frames lowers the target
//!   until it does. Lost parts and silent reports make it back off, as GCC
//!   does (draft-ietf-rmcat-gcc).
//! - [`Ladder`]: the encoder's target is the estimate times a margin; below
//!   it, the resolution and the frame rate step down rung by rung, and step
//!   up again only after the target has held above the next rung for a while.
//!
//! Times are [`Duration`](std::time::Duration)s on the caller's clock (the
//! vehicle's for sends, the station's for arrivals: only differences of
//! arrival times, and one-way delays against their own minimum, are used, so
//! the two clocks are never compared).

mod controller;
mod ladder;
mod pacer;
mod sender;

pub use controller::{Arrival, Config, Controller, Plan};
pub use ladder::{Ladder, Rung};
pub use pacer::{Pacer, Part};
pub use sender::{PartRef, VideoSender};
