"""Engines that run the closed loop: per tick (harness), paper lock-step, exact, Monte Carlo."""
