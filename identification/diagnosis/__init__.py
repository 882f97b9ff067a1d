"""``pam diagnose``: where the model misses the plant, which unmodelled effect causes it,
and how far the gap shrinks once that effect is added (see :mod:`.run`)."""
