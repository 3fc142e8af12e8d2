"""softtip_viz: Meshcat scenes, recorded animations and Matplotlib figures of softtip-pin rollouts."""
