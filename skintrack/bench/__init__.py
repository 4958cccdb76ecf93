"""`skintrack bench`: the paper's Table 1 on synthetic takes, with ablations and robustness variants.

- `config`: the motion table (BVH file -> paper motion type, time span), take kinds, variants, `BenchConfig`.
- `runner.run_bench(BenchConfig) -> BenchResult`: synthesise (cached), track (resumable), score, write.
- `table`: bench.json / bench.md writers and the issue's targets (`check_targets`).
"""

from skintrack.bench.config import BenchConfig
from skintrack.bench.results import BenchResult, VariantResult

__all__ = ["BenchConfig", "BenchResult", "VariantResult"]
