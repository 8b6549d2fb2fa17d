"""Test-session set-up."""

# glfw (imported by Gymnasium's MuJoCo rendering) rewrites its module globals at import, and that
# has failed with "dictionary changed size during iteration" when the first import happened inside
# a test with SB3's threads running: import it once here, before any test starts.
import cc_envs.locomotion.walkers  # noqa: F401
