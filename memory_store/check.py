"""`python -m memory_store.check <url>`: walk a memory store, print its stats and every problem.

Exit status 0 when the store is sound, 1 otherwise, 2 when its URL cannot be used at all (no
library for it, endpoint unreachable, no such bucket: nothing was checked). The function is memory_store.check
(in memory_store/checking.py); this module is only the command line.
"""

import sys

from memory_store.checking import main

if __name__ == "__main__":
    sys.exit(main())
