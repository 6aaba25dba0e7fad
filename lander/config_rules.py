"""The rules between a configuration's fields (each field's own range is declared beside
it in :mod:`lander.config`): what no single value can say is wrong, but two together can."""

from __future__ import annotations

from typing import Any

from lander.fields import ConfigError


def check_rules(cfg: Any, presets: tuple[str, ...]) -> None:
    """Raise :class:`ConfigError` naming the first rule ``cfg`` (a
    :class:`lander.config.Config`, which imports this module) breaks; ``presets``: the
    valid preset names (``compare_with`` must name another)."""
    if cfg.eqlm.steps_per_update > cfg.eqlm.minibatch:
        raise ConfigError("eqlm.steps_per_update must not exceed eqlm.minibatch")
    if (cfg.eqlm.minibatch - cfg.eqlm.steps_per_update) % 2:
        raise ConfigError(
            "eqlm.minibatch - eqlm.steps_per_update must be even (split equally between the "
            "demonstration and random-action memories)"
        )
    if cfg.study.a_seeds > cfg.select.best_agent_seeds:
        raise ConfigError("study.a_seeds must not exceed select.best_agent_seeds")
    if cfg.study.seed_episodes > cfg.select.episodes:
        raise ConfigError("study.seed_episodes must not exceed select.episodes")
    if not cfg.eqlm.pinv_rcond < 1:
        raise ConfigError("eqlm.pinv_rcond must lie in (0, 1): it is relative to the largest")
    if cfg.env.init_low[6] <= cfg.env.dry_mass:
        raise ConfigError("env.dry_mass must be below the initial mass")
    if any(lo > hi for lo, hi in zip(cfg.env.init_low, cfg.env.init_high, strict=True)):
        raise ConfigError("env.init_low must not exceed env.init_high")
    if any(k >= cfg.dqn.episodes for k in cfg.run.snapshots_before_end):
        raise ConfigError("run.snapshots_before_end must all lie below dqn.episodes")
    if cfg.dqn.batch_agent + cfg.dqn.batch_demo > cfg.dqn.buffer_size:
        raise ConfigError("dqn.buffer_size must hold at least one minibatch")
    if cfg.dqn.per_sample and cfg.dqn.margin_loss > 0:
        raise ConfigError("dqn.per_sample (the per-sample stand-in) has no margin loss")
    d = cfg.dqn
    if (d.per_sample or d.margin_loss > 0) and (d.clip_norm > 0 or d.loss_reduction != "mean"):
        raise ConfigError("dqn.clip_norm and loss_reduction 'sum' take plain minibatch steps")
    lo, hi = cfg.demos.region_v_i
    if not cfg.env.init_low[3] <= lo < hi <= cfg.env.init_high[3]:
        raise ConfigError(f"demos.region_v_i {(lo, hi)} must lie in Table 1's v_i range")
    if cfg.dqn.per_sample_chunks > cfg.dqn.batch_agent + cfg.dqn.batch_demo:
        raise ConfigError("dqn.per_sample_chunks must not exceed the minibatch's size")
    # the variants' names and seeds are checked where they are used
    # (lander.choices.check_variants), so that overriding dqn.seeds alone still loads
    if len(set(cfg.sensitivity.variants)) != len(cfg.sensitivity.variants):
        raise ConfigError("sensitivity.variants must not repeat a name")
    protocol = cfg.sensitivity.protocol_variants
    if len(set(protocol)) != len(protocol) or not set(protocol) <= set(cfg.sensitivity.variants):
        raise ConfigError(
            f"sensitivity.protocol_variants {list(protocol)} must be "
            f"distinct names of sensitivity.variants {list(cfg.sensitivity.variants)}: the "
            "protocol flies the seeds that stage trains"
        )
    if cfg.compare_with and (cfg.compare_with not in presets or cfg.compare_with == cfg.preset):
        raise ConfigError(
            f"compare_with must name another preset ({sorted(presets)}), got {cfg.compare_with!r}"
        )
