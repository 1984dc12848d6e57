// The page: the list of runs, a live run from its WebSocket stream, a replay of a recorded run.
//
// Live: /api/runs/<run>/stream sends a "snapshot" (the whole picture), then updates
// ("truth", "behaviour", "trackout", "plume", "vts", "dropped", "end"); they are folded into one
// scene and drawn at most once per animation frame. Replay: /api/runs/<run>/replay sends the
// whole run; the scene of cycle k is cut out of it as the slider or the clock moves.
"use strict";

(function () {
  const CPT = window.CPT;
  const $ = (id) => document.getElementById(id);
  const canvas = $("arena");
  const painter = new CPT.Painter(canvas);
  const TRAIL_POINTS = 240;

  let scene = null; // what is drawn
  let dirty = false;
  let socket = null;
  let replay = null; // {bundle, index, playing, speed, last}
  let mode = "idle";

  // -- status bar and drawing ---------------------------------------------------------------
  function fmt(x, digits) {
    return x === null || x === undefined ? "–" : Number(x).toFixed(digits);
  }

  function showCounts() {
    if (!scene) return;
    const c = scene.counts || {};
    $("k").textContent = scene.k;
    $("t").textContent = fmt(scene.t_s, 1) + " s";
    $("n-to").textContent = c.trackouts ?? 0;
    $("n-ok").textContent = c.successes ?? 0;
    $("sr").textContent = c.sr === null || c.sr === undefined ? "–" : (100 * c.sr).toFixed(0) + " %";
    $("n-open").textContent = c.open ?? 0;
    const a = scene.arena;
    $("run-title").textContent = `${a.run}`;
    $("run-meta").textContent = `field ${a.field} · ${a.method} · ${a.n_robots} robots · seed ${a.seed}` +
      (scene.ended ? ` · ended (${scene.ended.reason})` : mode === "live" ? " · live" : "");
  }

  function frame() {
    if (dirty && scene) {
      dirty = false;
      const drawn = painter.draw(scene);
      canvas.dataset.drawn = JSON.stringify(drawn);
      canvas.dataset.k = String(scene.k);
      canvas.dataset.trackouts = String((scene.trackouts || []).length);
      canvas.dataset.mode = mode;
      showCounts();
    }
    if (replay && replay.playing) stepReplay();
    window.requestAnimationFrame(frame);
  }

  function setScene(s) {
    scene = s;
    dirty = true;
    $("empty").hidden = true;
    canvas.hidden = false;
  }

  function flash(text, cls) {
    const box = $("events");
    const li = document.createElement("li");
    li.textContent = text;
    li.className = cls || "";
    box.prepend(li);
    while (box.children.length > 12) box.removeChild(box.lastChild);
  }

  // -- live ---------------------------------------------------------------------------------
  function stopAll() {
    if (socket) { socket.onclose = null; socket.close(); socket = null; }
    replay = null;
    $("replay-bar").hidden = true;
    $("events").replaceChildren();
  }

  function watchLive(run) {
    stopAll();
    mode = "live";
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    socket = new WebSocket(`${proto}//${location.host}/api/runs/${encodeURIComponent(run)}/stream`);
    $("conn").textContent = "connecting";
    socket.onopen = () => { $("conn").textContent = "live"; };
    socket.onclose = () => {
      $("conn").textContent = "disconnected";
      socket = null;
      window.setTimeout(() => { if (mode === "live" && location.hash === `#live/${run}`) watchLive(run); }, 2000);
    };
    socket.onmessage = (ev) => onUpdate(JSON.parse(ev.data));
  }

  function onUpdate(m) {
    if (m.type === "waiting") {
      $("empty").hidden = false;
      $("empty").textContent = `waiting for run ${m.run} to be announced…`;
      return;
    }
    if (m.type === "snapshot") {
      setScene({ arena: m.arena, k: m.k, t_s: m.t_s, robots: m.robots, trails: m.trails,
        trackouts: m.trackouts, open: m.open, counts: m.counts, plume: m.plume, vts: m.vts,
        ended: m.ended });
      return;
    }
    if (!scene) return;
    if (m.counts) scene.counts = m.counts;
    switch (m.type) {
      case "truth":
        scene.k = m.k;
        scene.t_s = m.t_s;
        for (const [id, r] of Object.entries(m.robots)) {
          scene.robots[id] = r;
          const trail = (scene.trails[id] = scene.trails[id] || []);
          trail.push([r.x, r.y]);
          if (trail.length > TRAIL_POINTS) trail.shift();
        }
        break;
      case "behaviour":
        if (scene.robots[m.robot]) scene.robots[m.robot].behaviour = m.new;
        if (m.open) {
          scene.open = scene.open.filter((o) => o.robot !== m.robot).concat([m.open]);
          flash(`k ${m.k}: robot ${m.robot} starts a Track-Out`, "to-start");
        }
        break;
      case "trackout":
        scene.trackouts.push(m.trackout);
        scene.open = scene.open.filter((o) => o.robot !== m.trackout.robot);
        flash(`k ${m.trackout.k_end}: robot ${m.trackout.robot} Track-Out ${m.trackout.index}: ` +
          `${m.trackout.outcome}`, m.trackout.outcome);
        break;
      case "plume":
        scene.plume = m.plume;
        break;
      case "vts":
        scene.vts = m.vts;
        break;
      case "dropped":
        if (scene.robots[m.robot]) scene.robots[m.robot].dropped = true;
        flash(`k ${m.k}: robot ${m.robot} dropped (${m.reason})`, "failure");
        break;
      case "end":
        scene.ended = m.end;
        flash(`run ended: ${m.end.reason} at k ${m.end.k}`, "end");
        refreshRuns();
        break;
    }
    dirty = true;
  }

  // -- replay -------------------------------------------------------------------------------
  async function startReplay(run) {
    stopAll();
    mode = "replay";
    $("conn").textContent = "loading replay";
    $("empty").hidden = false;
    $("empty").textContent = `loading ${run} (the plume is recomputed from the run's seed)…`;
    const resp = await fetch(`/api/runs/${encodeURIComponent(run)}/replay`);
    const bundle = await resp.json();
    if (!resp.ok) {
      $("empty").textContent = bundle.error || `cannot replay ${run}`;
      $("conn").textContent = "";
      return;
    }
    replay = { bundle, index: 0, playing: false, speed: Number($("speed").value), last: null, acc: 0 };
    const slider = $("slider");
    slider.max = String(Math.max(0, bundle.ks.length - 1));
    slider.value = "0";
    $("replay-bar").hidden = false;
    $("conn").textContent = "replay";
    showReplayAt(0);
  }

  function lastAtOrBefore(items, k, keyOf) {
    // Binary search: the last item whose key is <= k (items sorted by key), or null.
    let lo = 0, hi = items.length - 1, best = null;
    while (lo <= hi) {
      const mid = (lo + hi) >> 1;
      if (keyOf(items[mid]) <= k) { best = items[mid]; lo = mid + 1; } else hi = mid - 1;
    }
    return best;
  }

  function showReplayAt(index) {
    const b = replay.bundle;
    replay.index = index;
    const k = b.ks[index] ?? 0;
    const robots = {}, trails = {};
    for (const [id, pts] of Object.entries(b.robots)) {
      const p = pts[Math.min(index, pts.length - 1)];
      const beh = lastAtOrBefore(b.behaviours[id] || [], k, (e) => e[0]);
      robots[id] = { x: p[0], y: p[1], theta: p[2], behaviour: beh ? beh[1] : "wait", home: false, dropped: false };
      trails[id] = pts.slice(Math.max(0, index - TRAIL_POINTS), index + 1).map((q) => [q[0], q[1]]);
    }
    const done = b.trackouts.filter((t) => t.k_end <= k);
    const open = b.trackouts.filter((t) => t.k_start <= k && t.k_end > k)
      .map((t) => ({ robot: t.robot, k_start: t.k_start, start: t.start }));
    const wins = done.filter((t) => t.outcome === "success").length;
    const completed = done.filter((t) => t.outcome !== "cut").length;
    const vts = b.vts.filter((v) => v.k === undefined || v.k <= k);
    setScene({
      arena: b.arena, k, t_s: k * b.cycle_s, robots, trails, trackouts: done, open,
      counts: { trackouts: completed, successes: wins, sr: completed ? wins / completed : null, open: open.length },
      plume: lastAtOrBefore(b.plume, k, (f) => f.k), vts,
      ended: index === b.ks.length - 1 ? b.ended : null,
    });
    $("slider").value = String(index);
    $("replay-k").textContent = `k ${k} / ${b.ks[b.ks.length - 1]}`;
  }

  function stepReplay() {
    const now = performance.now();
    if (replay.last === null) replay.last = now;
    const b = replay.bundle;
    // speed x simulated seconds per wall second; cycle_s simulated seconds per cycle.
    replay.acc += ((now - replay.last) / 1000) * replay.speed / b.cycle_s;
    replay.last = now;
    let index = replay.index;
    while (replay.acc >= 1 && index < b.ks.length - 1) {
      replay.acc -= 1;
      index++;
    }
    if (index !== replay.index) showReplayAt(index);
    if (index >= b.ks.length - 1) setPlaying(false);
  }

  function setPlaying(on) {
    if (!replay) return;
    if (on && replay.index >= replay.bundle.ks.length - 1) showReplayAt(0);
    replay.playing = on;
    replay.last = null;
    replay.acc = 0;
    $("play").textContent = on ? "pause" : "play";
  }

  $("play").addEventListener("click", () => setPlaying(!(replay && replay.playing)));
  $("slider").addEventListener("input", (ev) => { if (replay) showReplayAt(Number(ev.target.value)); });
  $("speed").addEventListener("change", (ev) => { if (replay) replay.speed = Number(ev.target.value); });

  // -- the list of runs ---------------------------------------------------------------------
  function cell(text, cls) {
    const td = document.createElement("td");
    td.textContent = text;
    if (cls) td.className = cls;
    return td;
  }

  async function refreshRuns() {
    let data;
    try {
      data = await (await fetch("/api/runs")).json();
    } catch (err) {
      $("runs-note").textContent = "the viewer is not answering";
      return;
    }
    $("runs-note").textContent = data.error || "";
    const body = $("runs-body");
    const rows = [];
    const known = new Set(data.runs.map((r) => r.run));
    const live = data.live.filter((r) => !known.has(r.run) && !r.ended)
      .map((r) => ({ ...r, status: "running", live: true }));
    for (const r of live.concat(data.runs)) {
      const tr = document.createElement("tr");
      tr.dataset.run = r.run;
      const state = r.live ? "live" : r.status;
      tr.append(cell(r.run, "run"), cell(r.field ?? ""), cell(r.method ?? ""), cell(state, "state " + state),
        cell(r.trackouts ?? ""), cell(r.sr === null || r.sr === undefined ? "" : (100 * r.sr).toFixed(0) + " %"));
      tr.addEventListener("click", () => {
        location.hash = (state === "ended" ? "#replay/" : "#live/") + r.run;
      });
      rows.push(tr);
    }
    body.replaceChildren(...rows);
    if (!location.hash) {
      const first = live[0] || data.runs.find((r) => r.live);
      if (first) location.hash = "#live/" + first.run;
    }
  }

  function route() {
    const [what, run] = location.hash.slice(1).split("/");
    if (what === "live" && run) watchLive(decodeURIComponent(run));
    else if (what === "replay" && run) startReplay(decodeURIComponent(run));
    for (const tr of $("runs-body").children) tr.classList.toggle("selected", tr.dataset.run === run);
  }

  window.addEventListener("hashchange", route);
  window.addEventListener("resize", () => { dirty = true; });
  $("refresh").addEventListener("click", refreshRuns);
  window.cptViewer = { scene: () => scene, replay: () => replay, setPlaying, showReplayAt };
  refreshRuns().then(route);
  window.setInterval(refreshRuns, 5000);
  window.requestAnimationFrame(frame);
})();
