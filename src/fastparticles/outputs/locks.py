"""One writer at a time per output: the lock beside it (``.<name>.lock``), and
the removal of the partials of writers known to have exited."""

import errno
import os
import re
import stat

try:
    import fcntl
except ImportError:  # not on POSIX: no lock, the other promises hold
    fcntl = None  # type: ignore[assignment]

from .targets import OutputRefused, _vtk_names, _why


def remove_abandoned(path, pids):
    """Remove the partial outputs of ``path`` written by the processes ``pids``.

    Only for a caller that knows those processes have exited (a batch, of the
    workers it started and joined): their partials are then abandoned for
    sure.  Takes the lock of ``path`` first, so no writer is active on it;
    does nothing if one is.  A vtk partial loses only the files a vtk writer
    writes (then the directory, if that empties it).  Returns the names removed.
    """
    path = os.path.abspath(str(path))
    parent, base = os.path.split(path)
    mine = re.compile(re.escape(base) + r"\.partial-(\d+)-[A-Za-z0-9_]+\Z")
    ours = _vtk_names(os.path.splitext(base)[0])
    removed = []
    try:
        held = lock(path, "busy")
    except OutputRefused:
        return removed
    with held:
        for name in os.listdir(parent):
            m = mine.match(name)
            if not m or int(m.group(1)) not in pids:
                continue
            p = os.path.join(parent, name)
            try:
                if os.path.isdir(p) and not os.path.islink(p):
                    for f in os.listdir(p):
                        if ours(f) and os.path.isfile(os.path.join(p, f)):
                            os.remove(os.path.join(p, f))
                    os.rmdir(p)
                else:
                    os.remove(p)
                removed.append(name)
            except OSError:
                pass
    return removed


class _Lock:
    """An exclusive ``flock`` on ``name``, held until :meth:`release`; the
    kernel drops it when the process dies, so a killed run never blocks the
    next one.  ``busy`` is the message of the :class:`OutputRefused` raised
    when another process holds it.

    The lock file is never reached through a symbolic link, and a file under
    ``name`` is written, truncated or removed only when it is a lock file:
    one this process creates, or a regular file, with no other link, that is
    empty or holds a lock file's text (:data:`_LOCK_TEXT`, left by a run that
    was killed).  Anything else under ``name`` is refused, untouched.
    """

    def __init__(self, name, busy):
        self.name, self.fd = name, None
        if fcntl is None:
            return
        flags = os.O_RDWR | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_NOFOLLOW", 0)
        while True:
            fd = self._open(flags)
            if fd is None:
                continue  # removed between two calls: try again
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                holder = _LOCK_TEXT.match(os.pread(fd, 64, 0).decode("ascii", "replace"))
                os.close(fd)
                if e.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                    raise OutputRefused(busy + (f" (pid {holder.group(1)})"
                                                if holder and holder.group(1) else "")) from None
                raise OutputRefused(f"cannot lock {name}: {_why(e)}") from None
            # The holder before us removes the file when it is done: a lock on
            # that removed file would not exclude a third process, so retry.
            if self._same(fd):
                break
            os.close(fd)
        try:
            text = os.pread(fd, 64, 0).decode("ascii", "replace")
            if not _LOCK_TEXT.match(text):  # not a lock file (the holder checked too)
                raise OutputRefused(self._foreign("is not a fastparticles lock file"))
            os.ftruncate(fd, 0)
            os.write(fd, f"fastparticles lock, pid {os.getpid()}\n".encode())
        except OSError as e:  # a full disk: no run can start here
            self.fd = fd
            self.release()
            raise OutputRefused(f"cannot write {name}: {_why(e)}") from None
        except BaseException:
            os.close(fd)
            raise
        self.fd = fd

    def _foreign(self, what):
        return (f"{self.name} {what}; fastparticles keeps its lock there and does not touch "
                "it: remove or rename it yourself, or choose another --out")

    def _open(self, flags):
        """A descriptor of the lock file (created if missing), or None if it
        vanished meanwhile; OutputRefused for anything but a lock file."""
        try:
            return os.open(self.name, flags | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            pass
        except OSError as e:
            raise OutputRefused(f"cannot create {self.name}: {_why(e)}") from None
        try:
            st = os.lstat(self.name)
        except FileNotFoundError:
            return None
        if stat.S_ISLNK(st.st_mode):
            raise OutputRefused(self._foreign("is a symbolic link"))
        if not stat.S_ISREG(st.st_mode):
            raise OutputRefused(self._foreign("is not a regular file"))
        try:  # O_NONBLOCK: a FIFO swapped in since the lstat does not hang us
            fd = os.open(self.name, flags | getattr(os, "O_NONBLOCK", 0))
        except FileNotFoundError:
            return None
        except OSError as e:
            if e.errno == errno.ELOOP:
                raise OutputRefused(self._foreign("is a symbolic link")) from None
            raise OutputRefused(f"cannot open {self.name}: {_why(e)}") from None
        st = os.fstat(fd)
        why = ("is not a regular file" if not stat.S_ISREG(st.st_mode) else
               "has other links" if st.st_nlink != 1 else
               "is not a fastparticles lock file"
               if not _LOCK_TEXT.match(os.pread(fd, 64, 0).decode("ascii", "replace"))
               else None)
        if why:
            os.close(fd)
            raise OutputRefused(self._foreign(why))
        return fd

    def _same(self, fd):
        """Whether ``fd`` is still the file under the lock's name."""
        try:
            now = os.lstat(self.name)
        except OSError:
            return False
        st = os.fstat(fd)
        return (now.st_dev, now.st_ino) == (st.st_dev, st.st_ino)

    def release(self):
        if self.fd is not None:
            if self._same(self.fd):  # unlink while holding it (see __init__), and
                try:                 # only the file we hold, not one put there since
                    os.unlink(self.name)
                except OSError:
                    pass
            os.close(self.fd)
            self.fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
        return False


#: The text of a lock file: empty (just created), this version's pid line, or
#: an earlier version's bare pid.
_LOCK_TEXT = re.compile(r"(?:(?:fastparticles lock, pid )?(\d{1,10})\n)?\Z")


def lock(path, busy):
    """Hold the lock of ``path`` (a file ``.<name>.lock`` beside it) while used
    as a context manager; :class:`OutputRefused` with ``busy`` if it is held."""
    path = os.path.abspath(str(path))
    return _Lock(os.path.join(os.path.dirname(path), "." + os.path.basename(path) + ".lock"),
                 busy)
