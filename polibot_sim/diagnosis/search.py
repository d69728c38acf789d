"""The stepwise search's machinery: simulations in a process pool, the sensitivities, the null copies and
the joint refits (the statistics are in :mod:`polibot_sim.diagnosis.stepwise`)."""
from __future__ import annotations

import copy
import threading
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np
from scipy import optimize

from ..cache import MISS, SimCache, bag_digest, config_digest, effects_digest, sim_key
from ..effects import catalog, changes_run, simulated_effects
from ..limits import pool
from ..validation.replay_sim import SimTrace, model_readings, simulate_bag
from ..validation.validate import validate_data
from . import stepwise as S
from .null import STEP_FACTORS, copy_config, null_copy

SENS_STEP = 0.02  # the sensitivity's finite-difference step, as a fraction of the parameter's range
SCAN = (0.125, 0.375, 0.625, 0.875)  # fractions of each parameter's range a final fit is also tried from
CONVERGED_RTOL = 2e-3  # a final fit is converged when fresh columns predict less gain than this share of its cost


def _job(job):
    kind, args = job
    if kind == "null":
        return null_copy(args)
    fd, cfg, effects, terrain, name = args
    return simulate_bag(fd, cfg, effects, terrain=terrain, name=name, readings=False)


def job_key(job) -> str:
    """The simulation cache's key of a pool job (:func:`polibot_sim.cache.sim_key`): a null copy is determined
    by the bag, the config, the effects, the terrain, the name, its index and the seed; a simulation by the
    first five."""
    kind, args = job
    fd, cfg, effects, terrain, name = args[:5]
    extra = {"index": args[5], "seed": args[6]} if kind == "null" else {}
    if kind == "null" and len(args) > 7 and args[7]:
        extra["start"] = "stratified"
    return sim_key(f"diagnosis.{kind}", bag=bag_digest(fd), config=config_digest(cfg),
                   effects=effects_digest(effects), terrain=terrain, name=name, **extra)


def with_measurement(trace: SimTrace, effs) -> SimTrace:
    t = copy.copy(trace)
    t.gps, t.yaw = model_readings(effs, trace.t, trace.gps, trace.yaw)
    return t


def _aligned(blocks: dict, base: dict) -> dict:
    """*blocks* on the nominal model's blocks of the same bag: a block the model's run has and this one lacks
    (the Eq. (11) torque is compared only where the run's own estimate is defined on enough straight driving)
    is zeros of its length, one the model's run lacks or of another length is left out, so that every residual
    vector of a search lines up with the others sample by sample."""
    out = {b: blocks[b] for b in base if b in blocks and len(blocks[b]) == len(base[b])}
    out.update({b: np.zeros(len(base[b])) for b in base if b not in out})
    return out


def _finest_first(copies: int) -> list[int]:
    """The null copies' indices in the order they go to the pool: those at the finest step (the costliest) first,
    so that the pool's workers end together (the last one at 0.5x alone left a worker idle 3 s of the asphalt
    bag's 11 s of interval copies)."""
    return sorted(range(copies), key=lambda b: STEP_FACTORS[b % len(STEP_FACTORS)])


def _done(value) -> Future:
    """A finished future (an evaluation where there is no pool)."""
    f = Future()
    f.set_result(value)
    return f


class Race:
    """Two refits side by side, the runner-up's stopped early when it can no longer matter.  The runner-up
    follows in lock step: before its evaluation j it waits until the leader has started its evaluation j
    (it goes on) or has finished with fewer; then it asks *moot(leader_cost, lowest)*, *lowest* being the
    lowest cost it could still reach.  What it decides depends on the two refits' evaluation counts
    only, never on which thread ran first."""

    def __init__(self, moot):
        self.moot = moot
        self.cv = threading.Condition()
        self.n_started, self.done, self.cost = 0, False, None

    def started(self, n: int) -> None:
        with self.cv:
            self.n_started = n
            self.cv.notify_all()

    def finish(self, cost) -> None:
        with self.cv:
            self.done, self.cost = True, cost
            self.cv.notify_all()

    def follow(self, n_eval: int, lowest: float) -> bool:
        with self.cv:
            self.cv.wait_for(lambda: self.done or self.n_started > n_eval)
            if self.n_started > n_eval or self.cost is None:
                return False
            lead = self.cost
        return bool(self.moot(lead, lowest))


class Search:
    """Evaluations of effect sets on the cases, shared by the steps: the baseline, the null copies' blocks
    and every parameter's sensitivity column."""

    def __init__(self, cases, cfg, base_effects, names, sig, workers: int = 2, copies: int = 6, seed: int = 0,
                 cache: SimCache | None = None, starts: bool = False):
        self.cases, self.cfg, self.base, self.sig = cases, cfg, list(base_effects), sig
        self.seed = seed  # the null copies' (at the nominal model and at a fit)
        # each case's ground as its simulations meet it (the bag's own where the case names none)
        self.grounds = [c.ground for c in cases]
        self.cache = cache if cache is not None else SimCache(None)
        self.cat = catalog()
        self.names = list(names)
        self.ex = pool(workers) if workers > 1 else None  # at most one a CPU; they end with this process
        self.workers = workers
        self.n_sim = 0  # simulations asked of the cache or the pool (one the search already has is not one more)
        self.n_shared = 0  # simulations the search already had or had in flight (the same physics asked again)
        self._sims = {}  # job key -> the future of its result, for every simulation of this search
        self._seen = {}  # (names, theta) -> (validations, blocks) of every refit evaluation
        self._inflight = {}  # (names, theta) -> (effects, futures) of evaluations under way
        self._lock = threading.Lock()
        self._lock_sims = threading.Lock()
        self._prepared = self.ex is None  # the static analyses the pool's workers inherit (_prepare), made once
        self._spec_stop = None
        # the sensitivity columns at off: of the near-linear effects only (a soil's off is firm ground, another
        # law; its columns are taken at its fit, set_columns)
        self.layout = [(n, j) for n in self.names if self.cat[n].linear for j in range(len(self.cat[n].params))]
        self._columns_and_null(copies, seed, starts)

    def close(self):
        with self._lock:  # the speculation submits under the lock: none is left half-way when the pool shuts
            self.stop_speculation()
        if self.ex is not None:
            self.ex.shutdown()

    def _submit(self, job, speculative: bool = False) -> Future:
        """The job's result: the one this search already has or has in flight (the same key), from the simulation
        cache, or run in the pool (and stored when it ends).  A job whose inputs cannot be keyed exactly
        (polibot_sim.cache.digest) runs without the cache."""
        try:
            key = job_key(job)
        except TypeError:
            key = None
        with self._lock_sims:
            if key is not None and key in self._sims:
                self.n_shared += 1
                return self._sims[key]
            self.n_sim += 1
            hit = self.cache.get(key, speculative) if key is not None else MISS
            if hit is not MISS:
                fut = self._sims[key] = _done(hit)
                return fut
            if self.ex is not None:
                self._prepare()
                fut = self.ex.submit(_job, job)
                if key is not None:
                    self._sims[key] = fut
                    fut.add_done_callback(lambda f: self.cache.put(key, f.result())
                                          if not f.cancelled() and f.exception() is None else None)
                return fut
            fut = Future()  # no pool: run here, outside the lock (another thread's simulation may run beside it)
            if key is not None:
                self._sims[key] = fut
        try:
            out = _job(job)
        except BaseException as exc:
            fut.set_exception(exc)
            raise
        fut.set_result(out)
        if key is not None:
            self.cache.put(key, out)
        return fut

    def _prepare(self) -> None:
        """Before the pool's first job: the static analyses (polibot_sim.model.builder.static_setup) of the model's
        config and of the null copies' (their time steps), made here in threads (MuJoCo's stepping releases the
        GIL), so that the workers, forked after, inherit them instead of each making all three (0.5 s each)."""
        if self._prepared:
            return
        self._prepared = True
        from ..physics.core import prepare
        phys = [e for e in self.base if e.kind == "physical"]

        def run(c):
            try:
                prepare(c, phys)
            except Exception:  # noqa: BLE001 - the job that needs it raises it again, where it is reported
                pass
        cfgs = [self.cfg] + [copy_config(self.cfg, b) for b in range(len(STEP_FACTORS))]
        threads = [threading.Thread(target=run, args=(c,), daemon=True) for c in cfgs]
        for t in threads:
            t.start()
        for t in threads:
            t.join()

    def _map(self, jobs):
        return [f.result() for f in [self._submit(j) for j in jobs]]

    def _validate(self, i, effs, trace):
        c = self.cases[i]
        return validate_data(c.fd, self.cfg, effs, name=c.name, terrain=c.terrain, sim=trace)

    def effects_at(self, names, theta) -> list:
        out, k = [], 0
        for n in names:
            cls = self.cat[n]
            vals = {p.name: float(np.clip(theta[k + j], p.lo, p.hi)) for j, p in enumerate(cls.params)}
            k += len(cls.params)
            out.append(cls(**vals))
        return out

    def _sim_jobs(self, effs, base: bool = False):
        """The jobs that simulate *effs* on every case (none when they change only what sensors read, unless
        *base*: the model's own run).  A job simulates the effects that shape the run (the model's and *effs*',
        :func:`~polibot_sim.effects.catalog.simulated_effects`: the physical ones, and a heading bias on a grade),
        and returns it as run (``readings=False``): what the sensors read under the measurement effects is
        applied to its trace afterwards (:meth:`_finish`), to the bit as :func:`simulate_bag` applies it, so that
        evaluations that differ in a measurement effect only (a scan or a finite-difference column of an antenna
        offset) share one simulation."""
        if not base and not any(changes_run(effs, self.base, g) for g in self.grounds):
            return []
        return [("sim", (c.fd, self.cfg, simulated_effects(self.base + list(effs), g), c.terrain, c.name))
                for c, g in zip(self.cases, self.grounds)]

    def _finish(self, effs, traces):
        if not traces:
            traces = [with_measurement(tr, effs) for tr in self.traces]
        else:  # the physics' runs: what the model's sensors read under every measurement effect
            traces = [with_measurement(tr, self.base + list(effs)) for tr in traces]
        vals = [self._validate(i, self.base + list(effs), tr) for i, tr in enumerate(traces)]
        blocks = [S.blocks_of(v, self.sig) for v in vals]
        if hasattr(self, "base_blocks"):
            blocks = [_aligned(b, b0) for b, b0 in zip(blocks, self.base_blocks)]
        return vals, blocks

    def evaluate_many(self, sets) -> list:
        """(validations, blocks) for each list of effects in *sets*, their simulations in one pool map."""
        jobs = [self._sim_jobs(e) for e in sets]
        flat = self._map([j for js in jobs for j in js])
        out, k = [], 0
        for effs, js in zip(sets, jobs):
            out.append(self._finish(effs, flat[k:k + len(js)]))
            k += len(js)
        return out

    def _probe(self, n, j):
        """The effect *n* at off with parameter *j* moved by the finite-difference step, and that step."""
        p = self.cat[n].params[j]
        h = SENS_STEP * (p.hi - p.lo)
        if p.off + h > p.hi:
            h = -h
        vals = {q.name: q.off for q in self.cat[n].params}
        vals[p.name] = p.off + h
        return self.cat[n](**vals), h

    def start_of(self, name) -> np.ndarray:
        """Where a fit of the effect *name* alone starts: each parameter's ``start``, or its off."""
        return np.array([q.off if q.start is None else q.start for q in self.cat[name].params], float)

    def _columns_and_null(self, copies, seed, starts: bool = False):
        """The baseline, the null copies and the sensitivity columns, their simulations in one pool map.  With
        *starts*: the evaluation of each nonlinear effect that requires none alone at its start (the diagnosis
        screens each there before any other is kept) submitted first, not waited for: a soil's run is the
        longest job, and after this map it would run alone."""
        if starts:
            for n in self.names:
                if not self.cat[n].linear and not self.cat[n].requires:
                    for job in self._sim_jobs(self.effects_at([n], self.start_of(n))):
                        self._submit(job)
        probes = [self._probe(n, j) for n, j in self.layout]
        nc = len(self.cases)
        order = _finest_first(copies)
        null_jobs = [("null", (c.fd, self.cfg, self.base, c.terrain, c.name, b, seed))
                     for b in order for c in self.cases]
        base_jobs = self._sim_jobs([], base=True)
        sim_jobs = [self._sim_jobs([e]) for e, _ in probes]
        flat = self._map(null_jobs + base_jobs + [j for js in sim_jobs for j in js])
        self.traces = [with_measurement(tr, self.base) for tr in flat[len(null_jobs):len(null_jobs) + nc]]
        self.base_vals = [self._validate(i, self.base, tr) for i, tr in enumerate(self.traces)]
        self.base_blocks = [S.blocks_of(v, self.sig) for v in self.base_vals]
        self.null_blocks = []
        at = {b: i for i, b in enumerate(order)}
        for b in range(copies):
            bags = flat[at[b] * nc:(at[b] + 1) * nc]
            self.null_blocks.append(self._copy_blocks(bags, self.base, self.traces))
        k = len(null_jobs) + nc
        self.columns = {}
        for (key, (eff, h)), js in zip(zip(self.layout, probes), sim_jobs):
            _, blocks = self._finish([eff], flat[k:k + len(js)])
            k += len(js)
            self.columns[key] = [{b: (blk[b] - base[b]) / h for b in blk if b in base and len(blk[b]) == len(base[b])}
                                 for blk, base in zip(blocks, self.base_blocks)]

    # ----------------------------------------------------------------------------------- linear algebra
    def X(self, names, blocks) -> np.ndarray:
        cols = [S.vec(self.columns[(n, j)], blocks) for n in names for j in range(len(self.cat[n].params))]
        return np.stack(cols, axis=1) if cols else np.zeros((len(S.vec(self.base_blocks, blocks)), 0))

    def _copy_blocks(self, bags, model, traces) -> list[dict]:
        """One copy's residual blocks on every case: its bags validated under *model* against *traces* (the
        model's own runs), aligned on the nominal model's blocks."""
        return [_aligned(S.blocks_of(validate_data(fd, self.cfg, model, name=c.name, terrain=c.terrain, sim=tr),
                                     self.sig), b0)
                for fd, c, tr, b0 in zip(bags, self.cases, traces, self.base_blocks)]

    def null_vecs(self, blocks) -> list[np.ndarray]:
        return [S.vec(nb, blocks) for nb in self.null_blocks]

    def null_vecs_at(self, names, theta, blocks) -> list[np.ndarray]:
        """The residual copies of the *fitted* model (the effects *names* at *theta*): bags it would record of
        itself, made as the nominal model's copies are (:mod:`.null`, the same seeds and steps, the initial
        heading's offset stratified), each validated against its own run.  The parametric bootstrap at the
        estimate, behind the fitted parameters' intervals: the nominal model's copies spread a fitted parameter
        differently where the effects change the path the noise acts on (coverage case 21, a heading bias and a
        radius asymmetry: the bias's standard error 0.085 deg from the nominal copies, 0.163 from the fitted
        model's, the estimate's spread over 12 noise seeds 0.173; ``bench/interval_spread.py``)."""
        effs = self.effects_at(names, theta)
        if not effs:
            return self.null_vecs(blocks)
        model = self.base + effs
        order = _finest_first(len(self.null_blocks))
        jobs = [("null", (c.fd, self.cfg, model, c.terrain, c.name, b, self.seed, True))
                for b in order for c in self.cases]
        (vals, _), copies = self.evaluate_many([effs])[0], self._map(jobs)
        nc, runs, at = len(self.cases), [v.sim for v in vals], {b: i for i, b in enumerate(order)}
        return [S.vec(self._copy_blocks(copies[at[b] * nc:(at[b] + 1) * nc], model, runs), blocks)
                for b in range(len(self.null_blocks))]

    def refit(self, names, theta0, cur_blocks, blocks, max_eval: int | None = None, stop=None, race=None,
              leads: bool = True, J0=None):
        """Joint Gauss-Newton refit of the effects *names* on *blocks*, from theta0 (at most *max_eval*
        evaluations); returns (theta, validations, blocks per case, cost, n_eval, J).  *stop(lowest)* ends it
        once the lowest cost it could still reach (its cost less twice the linear model's gain over the box:
        a margin for the nonlinearity) no longer matters.  With a :class:`Race`, the refit *leads* it (the best
        candidate's) or follows it (the runner-up's).  *J0*: the first Jacobian (default the columns, X)."""
        cls = [self.cat[n] for n in names]
        lo, hi = self._bounds(names)
        n_calls = [0]

        def started():
            n_calls[0] += 1
            if race is not None and leads:
                race.started(n_calls[0])

        evaluate = self._evaluator(names, blocks, started)

        def _should_stop(n, lowest):
            return bool(stop is not None and stop(lowest)) or bool(race is not None and not leads
                                                                  and race.follow(n, lowest))

        cost = None
        try:
            th, r, cost, n_eval, J = S.gauss_newton(
                evaluate, theta0, self.X(names, blocks) if J0 is None else J0, lo, hi,
                r0=S.vec(cur_blocks, blocks) if cur_blocks is not None else None, max_eval=max_eval,
                min_eval=len(cls[-1].params) if cls else 1,
                before_eval=lambda n, c, g: _should_stop(n, c - 2.0 * g))
        finally:
            if race is not None and leads:
                race.finish(cost)
        vals, blk = self._seen.get(self._key(names, th), (None, cur_blocks))
        return th, vals, blk, cost, n_eval, J

    def _bounds(self, names) -> tuple[np.ndarray, np.ndarray]:
        ps = [p for n in names for p in self.cat[n].params]
        return np.array([p.lo for p in ps]), np.array([p.hi for p in ps])

    def _evaluator(self, names, blocks, started=None):
        """theta -> the residual vector on *blocks* of the model *names* at theta (each evaluation kept)."""
        def evaluate(th):
            if started is not None:
                started()
            vals, blk = self.evaluate_many([self.effects_at(names, th)])[0]
            self._seen[self._key(names, th)] = (vals, blk)
            return S.vec(blk, blocks)
        return evaluate

    def converged_fit(self, names, theta, blocks, rounds: int = 2):
        """The fit at *theta*, or at the point of :meth:`_best_start`'s scan that costs less, checked against
        fresh finite-difference columns, and Gauss-Newton resumed from there while they predict that the next
        step gains more than ``CONVERGED_RTOL`` of the cost (at most *rounds* times).  A refit's Broyden
        secant can stop short where the residual's path through the parameter space bends: a track slip of 0.2
        hidden in a steady arc was fitted at k 0.07, its torque residual 85x the truth's, with an interval that
        missed the truth.  Returns (theta, J, (validations, blocks)) at the final theta, J being the fresh
        columns there (for the intervals)."""
        self.stop_speculation()  # its columns are of the model as it was; theirs in flight are still reused
        lo, hi = self._bounds(names)
        th = self._best_start(names, np.asarray(theta, float), blocks)
        for k in range(rounds + 1):
            J, at = self.jacobian_at(names, th, blocks)
            r = S.vec(at[1], blocks)
            c = 0.5 * float(r @ r)
            step = optimize.lsq_linear(J, -r, bounds=(lo - th, hi - th)).x
            if k == rounds or not S.predicted_gain(J, r, step) > CONVERGED_RTOL * c:
                return th, J, at
            th_new = S.gauss_newton(self._evaluator(names, blocks), th, J, lo, hi, r0=r)[0]
            if np.array_equal(th_new, th):
                return th, J, at
            th = th_new

    def _best_start(self, names, theta, blocks) -> np.ndarray:
        """*theta*, or the point of a scan that costs less: each parameter in turn set to the fractions SCAN of
        its range, the others held (one pool map).  A refit from "off" can stop in a local minimum: on a steady
        arc the position residual is not monotonic in the track slip's k (clean bag, true k 0.255: the segment
        position cost 216 at k 0.02, 84 at 0.048, 207 at 0.08, 0 at the truth), and with noise the joint cost
        has a local minimum there, where a fit stopped at k 0.048 [-0.009, 0.106] (its cost above every null
        copy's).  A fit that leaves no more than the median null copy (the nominal model against bags of
        itself) is where a right model's fit ends up, and is not scanned."""
        seen = self._key(names, theta) in self._seen
        nulls = [0.5 * float(e @ e) for e in self.null_vecs(blocks)]
        if seen and nulls and self.cost_at(names, theta, blocks) <= np.median(nulls):
            return theta
        lo, hi = self._bounds(names)
        pts = []
        for j in range(len(theta)):
            for f in SCAN:
                th = theta.copy()
                th[j] = lo[j] + f * (hi[j] - lo[j])
                pts.append(th)
        new = [th for th in ([] if seen else [theta]) + pts if self._key(names, th) not in self._seen]
        for th, out in zip(new, self.evaluate_many([self.effects_at(names, th) for th in new])):
            self._seen[self._key(names, th)] = out
        costs = [self.cost_at(names, th, blocks) for th in [theta, *pts]]
        return [theta, *pts][int(np.argmin(costs))]  # the first of equals: theta

    def evaluation(self, names, theta) -> tuple:
        """(validations, blocks per case) of *names* at *theta*, evaluated now unless it was before."""
        key = self._key(names, theta)
        if key not in self._seen:
            self._seen[key] = self.evaluate_many([self.effects_at(names, theta)])[0]
        return self._seen[key]

    def cost_of(self, names, theta, blocks) -> float:
        """0.5 |r|^2 on *blocks* of *names* at *theta*, evaluated now unless it was before."""
        self.evaluation(names, theta)
        return self.cost_at(names, theta, blocks)

    def set_columns(self, names, theta, only: str) -> None:
        """The sensitivity columns of the effect *only* (a nonlinear one, in *names*) taken at *theta*: its own
        finite-difference points evaluated (one pool map; those made before reused), the other effects' columns
        left as they are."""
        points, hs = self._fd_points(names, theta)
        idx, j = [], 0
        for n in names:
            for _i in range(len(self.cat[n].params)):
                if n == only:
                    idx.append(j)
                j += 1
        need = [th for th in [np.asarray(theta, float)] + [points[j] for j in idx]
                if self._key(names, th) not in self._seen]
        for th, out in zip(need, self.evaluate_many([self.effects_at(names, th) for th in need])):
            self._seen[self._key(names, th)] = out
        base = self._seen[self._key(names, theta)][1]
        for i, j in enumerate(idx):
            blocks = self._seen[self._key(names, points[j])][1]
            self.columns[(only, i)] = [{b: (blk[b] - b0[b]) / hs[j] for b in blk
                                        if b in b0 and len(blk[b]) == len(b0[b])} for blk, b0 in zip(blocks, base)]

    def relinearise(self, kept, theta, names) -> None:
        """The sensitivity columns of the near-linear effects *names* (none of them in *kept*) taken at the model
        *kept* at *theta* instead of at the nominal model (one pool map; measurement effects need no simulation).
        A column at "off" is the nominal model's: where the kept effects change what another one does (a track
        slip pulls little on flat ground and hard up a grade), the linear prediction from it misjudges that
        effect's fit.  The null's gains and the refits' first Jacobians use the new columns too."""
        names = [n for n in names if n not in kept and self.cat[n].linear]
        probes, points = [], []
        for n in names:
            for j in range(len(self.cat[n].params)):
                eff, h = self._probe(n, j)
                probes.append((n, j, h))
                points.append(self.effects_at(kept, theta) + [eff])
        at = self.evaluation(kept, theta)[1] if kept else self.base_blocks
        for (n, j, h), (_vals, blocks) in zip(probes, self.evaluate_many(points)):
            self.columns[(n, j)] = [{b: (blk[b] - b0[b]) / h for b in blk if b in b0 and len(blk[b]) == len(b0[b])}
                                    for blk, b0 in zip(blocks, at)]

    def cost_at(self, names, theta, blocks) -> float:
        """0.5 |r|^2 on *blocks* of the evaluation of *names* at *theta* (one already made)."""
        return 0.5 * float(np.sum(S.vec(self._seen[self._key(names, theta)][1], blocks) ** 2))

    @property
    def n_evaluations(self) -> int:
        """Evaluations kept so far (each effect set at each theta once)."""
        return len(self._seen)

    @staticmethod
    def _key(names, theta) -> tuple:
        return tuple(names), tuple(float(x) for x in theta)

    def refit_many(self, jobs, stops=None, moot=None):
        """Several refits at once, in threads over the shared process pool; *stops*: each one's *stop* rule
        (:meth:`refit`).  With *moot(lead_cost, lowest)*, the first job's refit leads a :class:`Race` that
        the others follow: each stops once the first has finished and *moot* says that the lowest cost it could
        still reach no longer matters."""
        race = Race(moot) if moot is not None and len(jobs) > 1 else None
        stops = list(stops) if stops is not None else [None] * len(jobs)
        with ThreadPoolExecutor(max_workers=max(1, len(jobs))) as tp:
            return list(tp.map(lambda i: self.refit(*jobs[i][:5], stop=stops[i], race=race, leads=i == 0,
                                                    J0=jobs[i][5] if len(jobs[i]) > 5 else None),
                               range(len(jobs))))

    def speculate_jacobian(self, names, theta) -> None:
        """Start :meth:`jacobian_at`'s evaluations for the model *names* at *theta* on the pool's spare worker,
        one at a time (so they never delay the lone refit on the other), until :meth:`stop_speculation`:
        the intervals' columns of the model as it is, which the report needs if the step keeps nothing."""
        self.stop_speculation()
        enough = self._spec_stop = threading.Event()

        def run():
            for th in self._fd_points(names, theta)[0]:
                with self._lock:
                    if enough.is_set():
                        return
                    pending = self._claim(names, th, speculative=True)
                if pending is not None:
                    self._collect(self._key(names, th), pending)

        threading.Thread(target=run, daemon=True).start()

    def stop_speculation(self) -> None:
        if self._spec_stop is not None:
            self._spec_stop.set()

    def _claim(self, names, th, speculative: bool = False):
        """(effects, futures) of the evaluation at th: the one in flight, or a new one; None if done (lock held).
        *speculative*: claimed by the spare worker ahead of need (the cache counts its misses apart)."""
        key = self._key(names, th)
        if key in self._seen:
            return None
        if key not in self._inflight:
            effs = self.effects_at(names, th)
            jobs = self._sim_jobs(effs)
            futs = [self._submit(j, speculative) for j in jobs]
            self._inflight[key] = (effs, futs)
        return self._inflight[key]

    def _collect(self, key, pending) -> None:
        effs, futs = pending
        out = self._finish(effs, [f.result() for f in futs])
        with self._lock:
            self._seen[key] = out
            self._inflight.pop(key, None)

    def _fd_points(self, names, theta):
        """The points of the finite-difference columns at theta, and their steps."""
        cls = [self.cat[n] for n in names]
        ps = [p for c in cls for p in c.params]
        points, hs = [], []
        for j, p in enumerate(ps):
            h = SENS_STEP * (p.hi - p.lo)
            th = np.array(theta, float)
            if th[j] + h > p.hi:
                h = -h
            th[j] += h
            points.append(th)
            hs.append(h)
        return points, hs

    def jacobian_at(self, names, theta, blocks):
        """Finite-difference columns at theta (for the intervals): one evaluation per parameter, those
        :meth:`speculate_jacobian` made or has in flight reused, the rest in parallel."""
        self.stop_speculation()
        points, hs = self._fd_points(names, theta)
        with self._lock:
            pending = {self._key(names, th): self._claim(names, th) for th in [*points, np.asarray(theta, float)]}
        for key, pend in pending.items():
            if pend is not None:
                self._collect(key, pend)
        at = self._seen[self._key(names, theta)]  # the refit's last evaluation, usually
        r0 = S.vec(at[1], blocks)
        cols = [(S.vec(self._seen[self._key(names, th)][1], blocks) - r0) / h for th, h in zip(points, hs)]
        return np.stack(cols, axis=1), at
