import sys

from adpo_bench.cli import main

sys.exit(main())
