"""Process-wide memory settings for a process that analyses trays one after another.

Kept apart from the pipeline (and free of cv2 and numpy, so the CLI can call it before it
imports anything heavy): it changes the whole process's allocator, so the entry points (the
CLI, the host service, the benches) call it once at start-up; a library function must not do it
behind its caller's back.
"""

from __future__ import annotations

import ctypes
import functools
import platform


@functools.cache
def keep_freed_image_memory() -> None:
    """Call once at a process's start (the CLI, the host service, a bench): on glibc, keep freed
    image buffers for the next tray.

    A tray's analysis allocates and frees some 15-30 MB of images. glibc's adaptive defaults
    often hand that memory back to the OS after a tray, and the next tray faults it in again
    page by page: 10-18 ms of system time per tray on the bench machine, a tenth of the budget.
    With buffers under 32 MB taken from the heap and up to 64 MB of freed heap kept, they are
    reused instead. It changes the whole process's allocator, which is why a library function
    does not do it behind its caller's back. Other C libraries manage their heaps their own way:
    nothing is done there."""
    if platform.libc_ver()[0] != "glibc":
        return
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(_M_MMAP_THRESHOLD, 32 << 20)
        libc.mallopt(_M_TRIM_THRESHOLD, 64 << 20)
    except (OSError, AttributeError):
        pass


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)
