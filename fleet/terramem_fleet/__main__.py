"""``python -m terramem_fleet``."""

import sys

if __name__ == "__main__":
    try:
        from .cli import main
    except KeyboardInterrupt:  # Ctrl-C while still importing
        sys.exit(130)
    sys.exit(main())
