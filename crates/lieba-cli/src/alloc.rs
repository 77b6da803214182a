//! Running out of memory is an error, not an abort.
//!
//! Rust's default answer to a failed allocation is "memory allocation of N
//! bytes failed" and `abort()`: exit 134, with a core dump or a backtrace.
//! Under an address-space limit (`ulimit -v`) or with a problem too big for
//! the machine, that is what a user of `lieba` would see. This allocator is
//! the system's, except that a failed allocation prints one line naming the
//! size and the limit, and exits with status 1 at once (`_exit`: no
//! destructor or exit handler runs, as none can be trusted without memory).
//! Outputs are written to a temporary file and renamed (`lieba::io`), so an
//! exit here leaves no half-written result under an output's name.

use std::alloc::{GlobalAlloc, Layout, System};

/// The system allocator, reporting failure as above.
pub struct Reporting;

// SAFETY: every method forwards to `System` with the same arguments and
// returns its result; only a null result is intercepted, and that path
// never returns.
unsafe impl GlobalAlloc for Reporting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if p.is_null() {
            out_of_memory(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc_zeroed(layout) };
        if p.is_null() {
            out_of_memory(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if p.is_null() {
            out_of_memory(new_size);
        }
        p
    }
}

/// Prints the failure without allocating and ends the process (status 1).
#[cold]
fn out_of_memory(size: usize) -> ! {
    let mut line = Line::default();
    line.push(b"lieba: error: out of memory: an allocation of ");
    line.push_bytes(size as u64);
    line.push(b" failed");
    line.push_limit();
    line.push(b"\n");
    line.write_and_exit()
}

/// The message for worker threads that could not start under an
/// address-space limit: "cannot start N threads: … (likely out of memory:
/// the address space is limited to …)". A thread's stack and malloc arena
/// are address space too, so under `ulimit -v` the pool can fail to start
/// before any allocation fails. "Likely": the same error (EAGAIN) also
/// comes from a limit on processes (`ulimit -u`, a cgroup's `pids.max`).
/// `None` without an address-space limit (the error is then shown as it
/// is).
pub fn threads_under_limit(e: &lieba::Error) -> Option<String> {
    let lieba::Error::Threads { .. } = e else {
        return None;
    };
    let limit = address_space_limit()?;
    Some(format!(
        "{e} (likely out of memory: the address space is limited to {}{LIMIT_NOTE}",
        Line::bytes(limit)
    ))
}

/// The end of the limit's note, after its size.
const LIMIT_NOTE: &str = " by `ulimit -v`; every solver thread also reserves about 80 MiB of it)";

/// `RLIMIT_AS` in bytes, when it is set.
fn address_space_limit() -> Option<u64> {
    #[cfg(unix)]
    {
        let mut limit = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: getrlimit writes the struct it is given and allocates
        // nothing.
        let ok = unsafe { libc::getrlimit(libc::RLIMIT_AS, &mut limit) } == 0;
        if ok && limit.rlim_cur != libc::RLIM_INFINITY {
            return Some(limit.rlim_cur as u64);
        }
    }
    None
}

/// A fixed buffer for the message: the allocator cannot allocate.
struct Line {
    buf: [u8; 320],
    len: usize,
}

impl Default for Line {
    fn default() -> Self {
        Line {
            buf: [0; 320],
            len: 0,
        }
    }
}

impl Line {
    /// " (the address space is limited to …)" when `ulimit -v` is set.
    fn push_limit(&mut self) {
        if let Some(limit) = address_space_limit() {
            self.push(b" (the address space is limited to ");
            self.push_bytes(limit);
            self.push(LIMIT_NOTE.as_bytes());
        }
    }

    /// `n` as [`Line::push_bytes`] writes it.
    fn bytes(n: u64) -> String {
        let mut line = Line::default();
        line.push_bytes(n);
        String::from_utf8_lossy(&line.buf[..line.len]).into_owned()
    }

    fn push(&mut self, s: &[u8]) {
        let n = s.len().min(self.buf.len() - self.len);
        self.buf[self.len..self.len + n].copy_from_slice(&s[..n]);
        self.len += n;
    }

    /// `n` bytes, as "123456789 bytes (117.7 MiB)".
    fn push_bytes(&mut self, n: u64) {
        self.push_u64(n);
        self.push(b" bytes (");
        let tenths_mib = n.saturating_mul(10) / (1 << 20);
        self.push_u64(tenths_mib / 10);
        self.push(b".");
        self.push_u64(tenths_mib % 10);
        self.push(b" MiB)");
    }

    fn push_u64(&mut self, mut n: u64) {
        let mut digits = [0u8; 20];
        let mut i = digits.len();
        loop {
            i -= 1;
            digits[i] = b'0' + (n % 10) as u8;
            n /= 10;
            if n == 0 {
                break;
            }
        }
        self.push(&digits[i..]);
    }

    fn write_and_exit(&self) -> ! {
        #[cfg(unix)]
        // SAFETY: write(2) reads `len` initialised bytes of the buffer;
        // _exit(2) ends the process without running anything else.
        unsafe {
            libc::write(2, self.buf.as_ptr().cast(), self.len);
            libc::_exit(1)
        }
        #[cfg(not(unix))]
        {
            use std::io::Write;
            let _ = std::io::stderr().write_all(&self.buf[..self.len]);
            std::process::exit(1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Line;

    #[test]
    fn the_message_is_formatted_without_allocating() {
        let mut line = Line::default();
        line.push(b"an allocation of ");
        line.push_bytes(123_456_789);
        line.push(b" and ");
        line.push_u64(0);
        assert_eq!(
            std::str::from_utf8(&line.buf[..line.len]).unwrap(),
            "an allocation of 123456789 bytes (117.7 MiB) and 0"
        );
    }
}
