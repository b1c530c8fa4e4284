//! ASYNC_LOW_LATENCY on a serial tty (Linux): asks the driver to push
//! received bytes to the reader at once. On FTDI bridges (ftdi_sio) it also
//! sets the USB latency timer to 1 ms instead of 16 ms, which is what matters
//! at 1 kHz. ptys and CDC-ACM ports do not implement TIOCGSERIAL (ENOTTY or
//! EINVAL): then nothing is done, and nothing needs to be.
//!
//! No crate wraps TIOCGSERIAL/TIOCSSERIAL, so the struct is declared here
//! from `<linux/serial.h>` and the two ioctls go through nix's macros.

use std::os::fd::{AsRawFd, BorrowedFd};

/// `struct serial_struct` of `<linux/serial.h>` (uapi, stable layout).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
struct SerialStruct {
    type_: nix::libc::c_int,
    line: nix::libc::c_int,
    port: nix::libc::c_uint,
    irq: nix::libc::c_int,
    flags: nix::libc::c_int,
    xmit_fifo_size: nix::libc::c_int,
    custom_divisor: nix::libc::c_int,
    baud_base: nix::libc::c_int,
    close_delay: nix::libc::c_ushort,
    io_type: nix::libc::c_char,
    reserved_char: [nix::libc::c_char; 1],
    hub6: nix::libc::c_int,
    closing_wait: nix::libc::c_ushort,
    closing_wait2: nix::libc::c_ushort,
    iomem_base: *mut nix::libc::c_uchar,
    iomem_reg_shift: nix::libc::c_ushort,
    port_high: nix::libc::c_uint,
    iomap_base: nix::libc::c_ulong,
}

/// `ASYNC_LOW_LATENCY` = 1 << `ASYNCB_LOW_LATENCY` (13).
const ASYNC_LOW_LATENCY: nix::libc::c_int = 1 << 13;

nix::ioctl_read_bad!(tiocgserial, nix::libc::TIOCGSERIAL, SerialStruct);
nix::ioctl_write_ptr_bad!(tiocsserial, nix::libc::TIOCSSERIAL, SerialStruct);

/// Sets ASYNC_LOW_LATENCY on the open tty `fd`. `Ok(true)`: set (or already
/// set); `Ok(false)`: the driver has no such setting (pty, CDC-ACM).
pub(crate) fn set_low_latency(fd: BorrowedFd<'_>) -> nix::Result<bool> {
    // SAFETY: all-zero bytes are a valid SerialStruct (integers and a null
    // pointer); the kernel overwrites it.
    let mut ss: SerialStruct = unsafe { std::mem::zeroed() };
    // SAFETY: `fd` is borrowed, so it stays open for the whole call; `ss` is
    // a live, writable SerialStruct of the uapi layout (size pinned by
    // `layout_matches_the_uapi_header`), the only memory the kernel writes.
    match unsafe { tiocgserial(fd.as_raw_fd(), &mut ss) } {
        Ok(_) => {}
        Err(nix::errno::Errno::ENOTTY | nix::errno::Errno::EINVAL) => return Ok(false),
        Err(e) => return Err(e),
    }
    if ss.flags & ASYNC_LOW_LATENCY != 0 {
        return Ok(true);
    }
    ss.flags |= ASYNC_LOW_LATENCY;
    // SAFETY: `fd` is still borrowed and open; `ss` is the SerialStruct the
    // kernel filled above, which TIOCSSERIAL only reads.
    match unsafe { tiocsserial(fd.as_raw_fd(), &ss) } {
        Ok(_) => Ok(true),
        Err(nix::errno::Errno::ENOTTY | nix::errno::Errno::EINVAL) => Ok(false),
        Err(e) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::fd::AsFd;

    #[test]
    fn layout_matches_the_uapi_header() {
        // x86_64 and aarch64: 72 bytes (see <linux/serial.h>).
        #[cfg(target_pointer_width = "64")]
        assert_eq!(std::mem::size_of::<SerialStruct>(), 72);
    }

    #[test]
    fn a_pty_has_no_such_setting() {
        let pair = nix::pty::openpty(None, None).unwrap();
        assert_eq!(set_low_latency(pair.slave.as_fd()), Ok(false));
    }
}
