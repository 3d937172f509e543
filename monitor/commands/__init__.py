"""Sub-commands of the monitor CLI (one module each)."""


def prepare_plots_dir(value: str | None, flag: str = "--plots") -> None:
    """Create the plot directory ``value`` before a command's work, so a bad path is an error
    that names its flag at once instead of a traceback after minutes of work (None: no plots)."""
    import os

    if value is None:
        return
    d = os.path.abspath(value)
    if os.path.exists(d) and not os.path.isdir(d):
        raise ValueError(f"{flag} {value}: exists and is not a directory")
    parent = d if os.path.isdir(d) else os.path.dirname(d)
    if not os.path.isdir(parent) or not os.access(parent, os.W_OK):
        raise ValueError(f"{flag} {value}: cannot be created or written ({parent} is not a writable directory)")
    try:  # created now: a directory the system refuses (e.g. under /proc) fails here
        os.makedirs(d, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{flag} {value}: cannot be created ({exc.strerror or exc})") from None
