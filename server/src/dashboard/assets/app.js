// The evolve dashboard: a read-only page over the coordinator's /api routes. Routes live in the
// URL's hash (#/, #/run/ID, #/run/ID/generation/G, #/run/ID/genome/G); live data arrive on one
// server-sent-event stream (/api/events): "run" events (the progress stream) and "rates" events
// (workers, evaluations per second, and each active run's evaluations per second and live
// workers). Curves grow from "run" events; whole histories are read only when a page opens.
"use strict";

const state = {
  runs: new Map(),       // run id -> run row
  rates: { workers: [], evaluations_per_second: 0, activity: [] },
  curves: new Map(),     // run id -> [{generation, best_fitness, mean_fitness, worst_fitness}]
  events: null,
  replay: null,          // the running replay animation
};

const main = () => document.getElementById("main");

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs)) {
    if (value === undefined || value === null || value === false) continue;
    if (key === "class") node.className = value;
    else if (key === "style") {
      // Through the CSSOM: the page's policy refuses style attributes.
      for (const rule of String(value).split(";")) {
        const at = rule.indexOf(":");
        if (at > 0) node.style.setProperty(rule.slice(0, at).trim(), rule.slice(at + 1).trim());
      }
    }
    else if (key === "text") node.textContent = value;
    else if (key.startsWith("on")) node.addEventListener(key.slice(2), value);
    else node.setAttribute(key, value === true ? "" : value);
  }
  for (const child of children.flat()) {
    if (child === null || child === undefined) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return node;
}

const SVG = "http://www.w3.org/2000/svg";
function svg(tag, attrs = {}) {
  const node = document.createElementNS(SVG, tag);
  for (const [key, value] of Object.entries(attrs)) node.setAttribute(key, value);
  return node;
}

function fmt(value, digits = 3) {
  if (value === null || value === undefined || Number.isNaN(value)) return "–";
  const abs = Math.abs(value);
  if (abs !== 0 && (abs >= 1e5 || abs < 1e-3)) return value.toExponential(2);
  return value.toFixed(digits);
}

async function api(path) {
  const response = await fetch(path, { credentials: "same-origin", headers: { accept: "application/json" } });
  const body = await response.json().catch(() => ({}));
  if (!response.ok) throw new Error(body.error || `${response.status} ${response.statusText}`);
  return { status: response.status, body };
}

function crumbs(...parts) {
  const nav = document.getElementById("crumbs");
  nav.replaceChildren();
  parts.forEach((part, i) => {
    if (i > 0) nav.append(el("span", { class: "sep", text: "›" }));
    nav.append(part.href ? el("a", { href: part.href, text: part.text }) : el("span", { text: part.text }));
  });
}

function showError(error) {
  main().replaceChildren(el("section", { class: "card" }, el("p", { class: "error", text: String(error.message || error) })));
}

// ---- session -------------------------------------------------------------------------------

async function start() {
  const { body } = await api("/api/session");
  if (!body.authenticated) {
    showLogin();
    return;
  }
  document.getElementById("logout").hidden = !body.token_required;
  const { body: status } = await api("/api/status");
  for (const run of status.runs) state.runs.set(run.run_id, run);
  state.rates = { workers: status.workers, evaluations_per_second: status.evaluations_per_second, activity: status.activity };
  connect();
  window.addEventListener("hashchange", route);
  route();
}

function showLogin() {
  crumbs();
  const template = document.getElementById("login-template");
  main().replaceChildren(template.content.cloneNode(true));
  if (new URLSearchParams(location.search).has("denied")) document.getElementById("denied").hidden = false;
  document.getElementById("token").focus();
}

function connect() {
  const live = document.getElementById("live");
  const source = new EventSource("/api/events");
  state.events = source;
  source.addEventListener("open", () => { live.textContent = "live"; live.classList.add("on"); });
  source.addEventListener("error", () => { live.textContent = "reconnecting"; live.classList.remove("on"); });
  source.addEventListener("run", (event) => onRun(JSON.parse(event.data)));
  source.addEventListener("rates", (event) => {
    state.rates = JSON.parse(event.data);
    renderRates();
  });
}

// A progress event: the run's row, and the next point of its curve when a generation completed.
function onRun(run) {
  state.runs.set(run.run_id, run);
  const curve = state.curves.get(run.run_id);
  const done = completed(run);
  if (curve && run.best_fitness !== null && done > curve.length) {
    if (done === curve.length + 1) {
      curve.push({ generation: done - 1, best_fitness: run.best_fitness, mean_fitness: run.mean_fitness });
    } else {
      // Several generations in one step (a reconnect): read the curve once more.
      reloadCurve(run.run_id);
    }
  }
  renderRunRow(run);
  renderRunHeader(run);
  renderCurve(run.run_id);
}

// Evolved generations completed: all of them once the run finished or reached its selection
// round, else all but the one being evaluated.
function completed(run) {
  if (run.state === "finished" || run.selection_round) return run.evolved_generations;
  return Math.max(0, run.evolved_generations - 1);
}

async function reloadCurve(runId) {
  const { body } = await api(`/api/runs/${runId}/history`);
  state.curves.set(runId, body.generations);
  renderCurve(runId);
}

// ---- routes ---------------------------------------------------------------------------------

function route() {
  if (state.replay) { state.replay.stop(); state.replay = null; }
  const parts = location.hash.replace(/^#\/?/, "").split("/").filter(Boolean);
  const view = (() => {
    if (parts.length === 0) return runsPage();
    if (parts[0] === "run" && parts.length === 2) return runPage(Number(parts[1]));
    if (parts[0] === "run" && parts[2] === "generation") return generationPage(Number(parts[1]), Number(parts[3]));
    if (parts[0] === "run" && parts[2] === "genome") return genomePage(Number(parts[1]), Number(parts[3]));
    return Promise.reject(new Error("no such page"));
  })();
  Promise.resolve(view).catch(showError);
}

function runsPage() {
  crumbs({ text: "Runs" });
  const body = el("tbody", { id: "runs-body" });
  main().replaceChildren(
    el("div", { class: "stats", id: "rates" }),
    el("section", { class: "card" },
      el("h2", { text: "Runs" }),
      el("div", { class: "table-wrap" },
        el("table", { id: "runs" },
          el("thead", {}, el("tr", {},
            el("th", { text: "Run" }), el("th", { class: "hide-phone", text: "Behaviour" }), el("th", { class: "hide-phone", text: "State" }),
            el("th", { class: "num" }, el("span", { class: "hide-phone", text: "Generation" }), el("span", { class: "show-phone", text: "Gen" })),
            el("th", { class: "num", text: "Best" }),
            el("th", { class: "num", text: "Mean" }),
            el("th", { class: "num hide-phone", title: "results of the run accepted per second over the last minute", text: "Evals / s" }),
            el("th", { class: "num hide-phone", title: "workers holding a lease of the run, or that sent one of its results within the last lease period", text: "Workers" }),
            el("th", { class: "hide-phone", text: "Jobs" }))),
          body))),
    el("section", { class: "card" }, el("h2", { text: "Workers" }), el("div", { id: "workers" })));
  for (const run of [...state.runs.values()].sort((a, b) => a.run_id - b.run_id)) renderRunRow(run);
  renderRates();
}

// A run's evaluations per second and live workers now (none when the status does not list it).
function activityOf(runId) {
  const found = (state.rates.activity || []).find((a) => a.run_id === runId);
  return found || { run_id: runId, evaluations_per_second: 0, live_workers: 0 };
}

function runRow(run) {
  const activity = activityOf(run.run_id);
  const budget = run.selection_round && run.state !== "finished" ? `selection (${completed(run)} / ${run.generations})` : `${completed(run)} / ${run.generations}`;
  const share = run.generation_jobs_total ? run.generation_jobs_done / run.generation_jobs_total : 0;
  const row = el("tr", { class: "clickable", "data-run-id": run.run_id, "data-eval-rate": activity.evaluations_per_second, "data-live-workers": activity.live_workers, onclick: () => { location.hash = `#/run/${run.run_id}`; } },
    el("td", { class: "name" }, el("a", { href: `#/run/${run.run_id}`, text: `#${run.run_id} ${run.name}` }),
      el("span", { class: "show-phone" }, el("br"), el("span", { class: `state ${run.state}`, text: run.state }),
        el("span", { class: "muted", text: ` ${fmt(activity.evaluations_per_second, 1)}/s · ${activity.live_workers} w` }))),
    el("td", { class: "hide-phone", text: run.behaviour }),
    el("td", { class: "hide-phone" }, el("span", { class: `state ${run.state}`, text: run.state })),
    el("td", { class: "num", text: budget }),
    el("td", { class: "num best", text: fmt(run.best_fitness) }),
    el("td", { class: "num mean", text: fmt(run.mean_fitness) }),
    el("td", { class: "num rate hide-phone", text: fmt(activity.evaluations_per_second, 1) }),
    el("td", { class: "num workers hide-phone", text: activity.live_workers }),
    el("td", { class: "hide-phone" },
      el("span", { class: "progress", title: `${run.generation_jobs_done} / ${run.generation_jobs_total} jobs of this generation` },
        el("i", { style: `width:${(share * 100).toFixed(1)}%` })),
      ` ${run.jobs_done} / ${run.jobs_total}`));
  return row;
}

function renderRunRow(run) {
  const body = document.getElementById("runs-body");
  if (!body) return;
  const row = runRow(run);
  const old = body.querySelector(`tr[data-run-id="${run.run_id}"]`);
  if (old) old.replaceWith(row);
  else {
    const after = [...body.children].find((r) => Number(r.dataset.runId) > run.run_id);
    body.insertBefore(row, after || null);
  }
}

function renderRates() {
  const box = document.getElementById("curve-box");
  if (box && state.runs.has(Number(box.dataset.runId))) renderRunHeader(state.runs.get(Number(box.dataset.runId)));
  for (const run of state.runs.values()) renderRunRow(run);
  const rates = document.getElementById("rates");
  if (!rates) return;
  const threads = state.rates.workers.reduce((n, w) => n + w.threads, 0);
  rates.replaceChildren(
    el("div", { class: "stat" }, el("b", { id: "eval-rate", text: fmt(state.rates.evaluations_per_second, 1) }), el("span", { text: "evaluations / s, all runs" })),
    el("div", { class: "stat" }, el("b", { id: "worker-count", text: state.rates.workers.length }), el("span", { text: "live workers" })),
    el("div", { class: "stat" }, el("b", { text: threads }), el("span", { text: "trial threads" })),
    el("div", { class: "stat" }, el("b", { text: state.runs.size }), el("span", { text: "runs" })));
  const workers = document.getElementById("workers");
  if (!workers) return;
  if (!state.rates.workers.length) {
    workers.replaceChildren(el("p", { class: "muted", text: "No worker seen within the last lease period." }));
    return;
  }
  workers.replaceChildren(el("div", { class: "table-wrap" }, el("table", {},
    el("thead", {}, el("tr", {}, el("th", { text: "Worker" }), el("th", { class: "hide-phone", text: "Host" }),
      el("th", { class: "num", text: "Threads" }), el("th", { class: "num hide-phone", text: "Held" }), el("th", { class: "num", text: "Done" }))),
    el("tbody", {}, state.rates.workers.map((w) => el("tr", {},
      el("td", { text: w.worker_id.slice(0, 12) }), el("td", { class: "hide-phone", text: w.hostname }),
      el("td", { class: "num", text: w.threads }), el("td", { class: "num hide-phone", text: w.jobs_held }),
      el("td", { class: "num", text: w.jobs_done })))))));
}

async function runPage(runId) {
  const { body } = await api(`/api/runs/${runId}/history`);
  state.runs.set(runId, body.run);
  state.curves.set(runId, body.generations);
  const run = body.run;
  crumbs({ text: "Runs", href: "#/" }, { text: `#${run.run_id} ${run.name}` });
  main().replaceChildren(
    el("h1", { text: `Run #${run.run_id}: ${run.name}` }),
    el("div", { class: "grid two" },
      el("section", { class: "card" },
        el("h2", { text: "Fitness per generation" }),
        el("div", { id: "curve-box", "data-run-id": runId }),
        el("div", { class: "legend" },
          el("span", {}, el("i", { style: "background:var(--best)" }), "best"),
          el("span", {}, el("i", { style: "background:var(--mean)" }), "mean"))),
      el("section", { class: "card" }, el("h2", { text: "Run" }), el("dl", { class: "kv", id: "run-header" }))),
    el("section", { class: "card" }, el("h2", { text: "Generations" }), el("div", { class: "chips", id: "generations" })));
  renderRunHeader(run);
  renderCurve(runId);
}

function renderRunHeader(run) {
  const header = document.getElementById("run-header");
  const box = document.getElementById("curve-box");
  if (!header || !box || Number(box.dataset.runId) !== run.run_id) return;
  const rows = [
    ["behaviour", run.behaviour], ["state", run.state],
    ["generations", `${completed(run)} of ${run.generations} evolved` + (run.selection_round && run.state !== "finished" ? ", selection round" : "")],
    ["population", run.population], ["trials / genome", run.trials_per_genome],
    ["best fitness", fmt(run.best_fitness)], ["mean fitness", fmt(run.mean_fitness)],
    ["jobs", `${run.jobs_done} / ${run.jobs_total}`],
    ["evaluations / s", fmt(activityOf(run.run_id).evaluations_per_second, 1)],
    ["live workers", activityOf(run.run_id).live_workers],
  ];
  header.replaceChildren(...rows.flatMap(([k, v]) => [el("dt", { text: k }), el("dd", { text: v })]));
  if (run.output_genome_id) {
    header.append(el("dt", { text: "output" }), el("dd", {}, el("a", { href: `#/run/${run.run_id}/genome/${run.output_genome_id}`, text: `genome ${run.output_genome_id}` })));
  }
  const chips = document.getElementById("generations");
  if (chips) {
    const count = Math.max(completed(run), (state.curves.get(run.run_id) || []).length);
    chips.replaceChildren(...Array.from({ length: count }, (_, g) => el("a", { href: `#/run/${run.run_id}/generation/${g}`, text: `gen ${g}` })));
    if (!count) chips.append(el("span", { class: "muted", text: "No generation completed yet." }));
  }
}

function renderCurve(runId) {
  const box = document.getElementById("curve-box");
  if (!box || Number(box.dataset.runId) !== runId) return;
  const points = state.curves.get(runId) || [];
  const width = 640, height = 320, left = 56, right = 14, top = 14, bottom = 34;
  const chart = svg("svg", { id: "curve", class: "curve", viewBox: `0 0 ${width} ${height}`, role: "img", "aria-label": "best and mean fitness per generation", "data-points": points.length });
  const values = points.flatMap((p) => [p.best_fitness, p.mean_fitness]).filter(Number.isFinite);
  let lo = values.length ? Math.min(...values) : 0, hi = values.length ? Math.max(...values) : 1;
  if (hi - lo < 1e-12) { hi += 0.5; lo -= 0.5; }
  const pad = (hi - lo) * 0.08; lo -= pad; hi += pad;
  const lastGen = points.length ? points[points.length - 1].generation : 1;
  const gens = Math.max(lastGen, 1);
  const x = (g) => left + (g / gens) * (width - left - right);
  const y = (v) => top + (1 - (v - lo) / (hi - lo)) * (height - top - bottom);
  for (let k = 0; k <= 4; k++) {
    const v = lo + (k / 4) * (hi - lo);
    chart.append(svg("line", { class: "gridline", x1: left, x2: width - right, y1: y(v), y2: y(v) }));
    const label = svg("text", { x: left - 6, y: y(v) + 4, "text-anchor": "end" }); label.textContent = fmt(v, 2); chart.append(label);
  }
  const ticks = Math.min(gens, 8);
  for (let k = 0; k <= ticks; k++) {
    const g = Math.round((k / ticks) * gens);
    const label = svg("text", { x: x(g), y: height - bottom + 16, "text-anchor": "middle" }); label.textContent = g; chart.append(label);
  }
  const caption = svg("text", { x: (left + width - right) / 2, y: height - 4, "text-anchor": "middle" }); caption.textContent = "generation"; chart.append(caption);
  chart.append(svg("line", { class: "axis", x1: left, x2: left, y1: top, y2: height - bottom }));
  chart.append(svg("line", { class: "axis", x1: left, x2: width - right, y1: height - bottom, y2: height - bottom }));
  for (const series of ["mean", "best"]) {
    const key = `${series}_fitness`;
    const path = points.map((p) => `${x(p.generation).toFixed(1)},${y(p[key]).toFixed(1)}`).join(" ");
    chart.append(svg("polyline", { class: `line ${series}`, points: path }));
    for (const p of points) chart.append(svg("circle", { class: `point ${series}`, cx: x(p.generation), cy: y(p[key]), r: 3.2 }));
  }
  if (!points.length) {
    const empty = svg("text", { x: width / 2, y: height / 2, "text-anchor": "middle" }); empty.textContent = "waiting for the first generation"; chart.append(empty);
  }
  box.replaceChildren(chart);
}

async function generationPage(runId, generation) {
  const { body } = await api(`/api/runs/${runId}/generations/${generation}`);
  const run = body.run;
  crumbs({ text: "Runs", href: "#/" }, { text: `#${run.run_id} ${run.name}`, href: `#/run/${run.run_id}` }, { text: `generation ${generation}` });
  main().replaceChildren(
    el("h1", { text: `Run #${run.run_id}, generation ${generation}` }),
    el("section", { class: "card" },
      el("h2", { text: `${body.genomes.length} individuals, best first` }),
      el("div", { class: "table-wrap" }, el("table", { id: "individuals" },
        el("thead", {}, el("tr", {}, el("th", { text: "Rank" }), el("th", { text: "Genome" }), el("th", { class: "num", text: "Index" }),
          el("th", { class: "num", text: "Fitness" }), el("th", { class: "hide-phone", text: "Parents" }))),
        el("tbody", {}, body.genomes.map((g, rank) => el("tr", { class: "clickable", onclick: () => { location.hash = `#/run/${runId}/genome/${g.genome_id}`; } },
          el("td", { text: rank + 1 }),
          el("td", {}, el("a", { href: `#/run/${runId}/genome/${g.genome_id}`, text: `genome ${g.genome_id}` })),
          el("td", { class: "num", text: g.index }),
          el("td", { class: "num", text: fmt(g.fitness) }),
          el("td", { class: "hide-phone", text: g.parent_ids.join(", ") || "–" }))))))));
}

// ---- genome page and replay -----------------------------------------------------------------

function weightColour(w, scale) {
  const t = Math.max(-1, Math.min(1, w / scale));
  const alpha = 0.12 + 0.6 * Math.abs(t);
  return t >= 0 ? `rgba(31,111,235,${alpha})` : `rgba(209,36,47,${alpha})`;
}

async function genomePage(runId, genomeId, trial = 0) {
  const { body } = await api(`/api/runs/${runId}/genomes/${genomeId}`);
  const { run, genome } = body;
  crumbs({ text: "Runs", href: "#/" }, { text: `#${run.run_id} ${run.name}`, href: `#/run/${run.run_id}` },
    { text: `gen ${genome.generation}`, href: `#/run/${run.run_id}/generation/${genome.generation}` }, { text: `genome ${genome.genome_id}` });
  const scale = Math.max(1e-9, ...genome.weights.map(Math.abs));
  const trials = Math.max(1, run.trials_per_genome);
  const select = el("select", { id: "trial", "aria-label": "trial" },
    Array.from({ length: trials }, (_, t) => el("option", { value: t, text: `trial ${t}`, selected: t === trial })));
  select.addEventListener("change", () => loadReplay(runId, genomeId, Number(select.value)));
  main().replaceChildren(
    el("h1", { text: `Genome ${genome.genome_id}` }),
    el("div", { class: "grid two" },
      el("section", { class: "card replay" },
        el("h2", {}, "Replay ", select),
        el("canvas", { id: "arena", width: 560, height: 560 }),
        el("div", { class: "controls" },
          el("button", { id: "play", class: "primary", type: "button", text: "Pause" }),
          el("input", { id: "scrub", type: "range", min: 0, max: 0, value: 0, "aria-label": "time" }),
          el("span", { id: "clock", class: "muted", text: "" })),
        el("p", { id: "replay-status", class: "muted", text: "Asking a worker to replay this trial…" }),
        el("div", { id: "telemetry" })),
      el("div", {},
        el("section", { class: "card" }, el("h2", { text: "Genome" }), el("dl", { class: "kv" },
          el("dt", { text: "run" }), el("dd", {}, el("a", { href: `#/run/${run.run_id}`, text: `#${run.run_id} ${run.name}` })),
          el("dt", { text: "behaviour" }), el("dd", { text: genome.behaviour }),
          el("dt", { text: "generation" }), el("dd", { text: genome.generation }),
          el("dt", { text: "index" }), el("dd", { text: genome.index }),
          el("dt", { text: "fitness" }), el("dd", { text: fmt(genome.fitness) }),
          el("dt", { text: "parents" }), el("dd", { text: genome.parent_ids.join(", ") || "–" }))),
        el("section", { class: "card" }, el("h2", { text: `${genome.weights.length} weights` }),
          el("div", { class: "weights", id: "weights" }, genome.weights.map((w, i) =>
            el("div", { style: `background:${weightColour(w, scale)}`, title: `weight ${i}: ${w}` }, el("small", { text: `w${i}` }), fmt(w, 3))))))));
  loadReplay(runId, genomeId, trial);
}

async function loadReplay(runId, genomeId, trial) {
  if (state.replay) { state.replay.stop(); state.replay = null; }
  const status = document.getElementById("replay-status");
  status.textContent = "Asking a worker to replay this trial…";
  for (;;) {
    let answer;
    try {
      answer = await api(`/api/runs/${runId}/genomes/${genomeId}/replay?trial=${trial}`);
    } catch (error) {
      status.textContent = String(error.message || error);
      status.className = "error";
      return;
    }
    if (!document.getElementById("arena")) return;
    if (answer.status === 200) {
      state.replay = new Replay(answer.body);
      return;
    }
    status.textContent = "Waiting for a worker to run the replay…";
  }
}

const CHANNEL_COLOURS = ["#1f6feb", "#8250df", "#1a7f37", "#e8833a", "#bf3989"];

class Replay {
  constructor(trace) {
    this.trace = trace;
    this.canvas = document.getElementById("arena");
    this.context = this.canvas.getContext("2d");
    this.frame = 0;
    this.playing = true;
    this.last = null;
    this.speed = 2; // simulated seconds per real second
    this.scrub = document.getElementById("scrub");
    this.scrub.max = trace.frames.length - 1;
    this.scrub.addEventListener("input", () => { this.frame = Number(this.scrub.value); this.draw(); });
    this.button = document.getElementById("play");
    this.button.addEventListener("click", () => {
      this.playing = !this.playing;
      this.button.textContent = this.playing ? "Pause" : "Play";
      this.last = null;
      if (this.playing) this.request();
    });
    const status = document.getElementById("replay-status");
    status.className = "muted";
    status.textContent = `${trace.behaviour}, seed ${trace.seed}: fitness ${fmt(trace.fitness)}, ${trace.steps} steps, ${trace.termination}`;
    this.buildTelemetry();
    this.draw();
    this.request();
  }

  stop() { this.playing = false; if (this.handle) cancelAnimationFrame(this.handle); }

  request() { this.handle = requestAnimationFrame((t) => this.tick(t)); }

  tick(now) {
    if (!this.playing || !document.body.contains(this.canvas)) return;
    const frames = this.trace.frames;
    if (this.last !== null) {
      const elapsed = ((now - this.last) / 1000) * this.speed;
      const target = frames[this.frame].t + elapsed;
      let next = this.frame;
      while (next + 1 < frames.length && frames[next + 1].t <= target) next++;
      if (next === this.frame && this.frame + 1 < frames.length && elapsed > 0) {
        // Keep moving even when frames are further apart than one animation frame.
        if (frames[this.frame + 1].t - frames[this.frame].t <= elapsed * 1.5) next = this.frame + 1;
      }
      if (next !== this.frame) { this.frame = next; this.last = now; }
      if (this.frame >= frames.length - 1) { this.frame = 0; this.last = now; }
    } else {
      this.last = now;
    }
    this.draw();
    this.request();
  }

  buildTelemetry() {
    const box = document.getElementById("telemetry");
    const parts = [];
    if (this.trace.frames[0].ir.length) {
      parts.push(el("h2", { text: "IR readings" }),
        el("div", { class: "irbars", id: "irbars" }, this.trace.frames[0].ir.map(() => el("div", {}, el("i"), el("span")))),
        el("div", { class: "irlabels" }, this.trace.frames[0].ir.map((_, k) => el("span", { text: `s${k}` }))));
    }
    if (this.trace.channels.length) {
      parts.push(el("p", {}, "Selected: ", el("span", { id: "selected", class: "selected" })),
        el("canvas", { id: "ethogram", class: "ethogram", width: 600, height: 90 }),
        el("div", { class: "swatches" }, this.trace.channels.map((name, k) => el("span", {}, el("i", { style: `background:${CHANNEL_COLOURS[k]}` }), name)),
          el("span", {}, el("i", { style: "background:#d0d7de" }), "none")));
    }
    parts.push(el("p", { id: "motors", class: "muted" }));
    box.replaceChildren(...parts);
    if (this.trace.channels.length) this.drawEthogram();
  }

  drawEthogram() {
    const canvas = document.getElementById("ethogram");
    const g = canvas.getContext("2d");
    const frames = this.trace.frames;
    const rows = this.trace.channels.length;
    const rowHeight = canvas.height / rows;
    g.clearRect(0, 0, canvas.width, canvas.height);
    frames.forEach((f, i) => {
      const x = (i / frames.length) * canvas.width;
      const w = Math.max(1, canvas.width / frames.length + 0.5);
      if (f.selected === null || f.selected === undefined) return;
      g.fillStyle = CHANNEL_COLOURS[f.selected % CHANNEL_COLOURS.length];
      g.fillRect(x, f.selected * rowHeight + 1, w, rowHeight - 2);
    });
    this.ethogramBase = g.getImageData(0, 0, canvas.width, canvas.height);
  }

  draw() {
    const { arena, frames, robot_radius: radius, sensor_angles: sensors } = this.trace;
    const f = frames[this.frame];
    const g = this.context;
    const size = this.canvas.width;
    const margin = 12;
    const scale = (size - 2 * margin) / Math.max(arena.width, arena.height);
    const px = (x) => margin + x * scale;
    const py = (y) => size - margin - y * scale;
    g.clearRect(0, 0, size, size);
    g.fillStyle = "#ffffff";
    g.fillRect(px(0), py(arena.height), arena.width * scale, arena.height * scale);
    g.fillStyle = "#5d6b7e";
    for (const [cx, cy, hw, hh, angle] of arena.walls) {
      g.save();
      g.translate(px(cx), py(cy));
      g.rotate(-angle);
      g.fillRect(-hw * scale, -hh * scale, 2 * hw * scale, 2 * hh * scale);
      g.restore();
    }
    g.fillStyle = "#e8833a";
    for (const [cx, cy, r] of arena.cylinders) {
      g.beginPath(); g.arc(px(cx), py(cy), r * scale, 0, 2 * Math.PI); g.fill();
    }
    // The path so far.
    g.strokeStyle = "rgba(31,111,235,0.55)";
    g.lineWidth = 1.5;
    g.beginPath();
    for (let i = 0; i <= this.frame; i++) {
      const p = frames[i];
      if (i === 0) g.moveTo(px(p.x), py(p.y)); else g.lineTo(px(p.x), py(p.y));
    }
    g.stroke();
    // IR cones: longer and redder for higher readings.
    const rx = px(f.x), ry = py(f.y), r = Math.max(radius * scale, 4);
    f.ir.forEach((reading, k) => {
      const a = f.heading + sensors[k];
      const reach = r + 6 + (reading / 1023) * 3 * r;
      g.strokeStyle = `rgba(209,36,47,${0.25 + 0.75 * reading / 1023})`;
      g.lineWidth = 2;
      g.beginPath();
      g.moveTo(rx + Math.cos(a) * r, ry - Math.sin(a) * r);
      g.lineTo(rx + Math.cos(a) * reach, ry - Math.sin(a) * reach);
      g.stroke();
    });
    // The robot and its heading.
    const colour = f.selected !== null && f.selected !== undefined ? CHANNEL_COLOURS[f.selected % CHANNEL_COLOURS.length] : (f.collision ? "#d1242f" : "#1d2430");
    g.fillStyle = colour;
    g.beginPath(); g.arc(rx, ry, r, 0, 2 * Math.PI); g.fill();
    g.strokeStyle = "#ffffff"; g.lineWidth = 2;
    g.beginPath(); g.moveTo(rx, ry); g.lineTo(rx + Math.cos(f.heading) * r, ry - Math.sin(f.heading) * r); g.stroke();
    this.canvas.dataset.robotX = rx.toFixed(2);
    this.canvas.dataset.robotY = ry.toFixed(2);
    this.canvas.dataset.frame = this.frame;
    this.scrub.value = this.frame;
    document.getElementById("clock").textContent = `${f.t.toFixed(2)} s`;
    const bars = document.getElementById("irbars");
    if (bars) {
      [...bars.children].forEach((bar, k) => {
        bar.firstChild.style.height = `${(100 * f.ir[k] / 1023).toFixed(1)}%`;
        bar.lastChild.textContent = f.ir[k];
      });
    }
    const selected = document.getElementById("selected");
    if (selected) {
      selected.textContent = f.selected === null || f.selected === undefined ? "none" : this.trace.channels[f.selected];
      const ethogram = document.getElementById("ethogram");
      const eg = ethogram.getContext("2d");
      if (this.ethogramBase) eg.putImageData(this.ethogramBase, 0, 0);
      const x = (this.frame / frames.length) * ethogram.width;
      eg.fillStyle = "#1d2430"; eg.fillRect(x, 0, 2, ethogram.height);
      ethogram.dataset.cursor = x.toFixed(2);
    }
    document.getElementById("motors").textContent = `wheels ${fmt(f.left, 1)} / ${fmt(f.right, 1)}` + (f.collision ? " · touching" : "");
  }
}

start().catch(showError);
