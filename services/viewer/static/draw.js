// Drawing one picture of a run on a 2-D canvas: arena, plume, wind, VTs, Track-Outs, robots.
//
// A "scene" is plain data, the same for a live run and a replayed one (docs/viewer.md):
//   {arena, k, t_s, robots: {id: {x, y, theta, behaviour, home, dropped}},
//    trails: {id: [[x, y], ...]}, trackouts: [...], open: [...], plume, vts, counts, ended}
// World coordinates are metres with y up; the canvas transform maps them onto the canvas.
"use strict";

const CPT = (window.CPT = window.CPT || {});

CPT.BEHAVIOUR_COLOURS = {
  wait: "#9aa0a6",
  track_in: "#1f77b4",
  track_out: "#ff7f0e",
  reacquire: "#9467bd",
  home: "#2ca02c",
  done: "#1b7a1b",
};
CPT.OUTCOME_COLOURS = { success: "#2ca02c", failure: "#d62728", cut: "#8c8c8c" };
CPT.ROBOT_TRAIL_COLOURS = ["#3b6fb6", "#b65f3b", "#3bb68a", "#8a3bb6", "#b6a63b", "#3bb0b6",
  "#b63b78", "#6b8e23"];
const ROBOT_RADIUS_M = 0.15;

// Plume levels (0..255, log scale) to RGBA: transparent below the floor, then pale yellow to red.
const PLUME_LUT = (() => {
  const lut = new Uint8ClampedArray(256 * 4);
  const stops = [[0.0, [255, 247, 188, 0]], [0.25, [254, 227, 145, 70]],
    [0.55, [254, 153, 41, 140]], [0.8, [236, 112, 20, 185]], [1.0, [189, 0, 38, 220]]];
  for (let level = 1; level < 256; level++) {
    const t = (level - 1) / 254;
    let i = 0;
    while (i < stops.length - 2 && t > stops[i + 1][0]) i++;
    const [t0, c0] = stops[i];
    const [t1, c1] = stops[i + 1];
    const f = Math.min(1, Math.max(0, (t - t0) / (t1 - t0)));
    for (let c = 0; c < 4; c++) lut[level * 4 + c] = c0[c] + f * (c1[c] - c0[c]);
  }
  return lut;
})();

// Q to a colour: blue (low) through pale to red (high), over the Q range of the VTs drawn.
CPT.qColour = function (q, qMin, qMax) {
  if (q === null || q === undefined) return "rgba(90, 90, 90, 0.55)";
  const span = Math.max(1e-9, qMax - qMin);
  const t = Math.min(1, Math.max(0, (q - qMin) / span));
  const r = Math.round(40 + 200 * t);
  const g = Math.round(90 + 60 * (1 - Math.abs(2 * t - 1)));
  const b = Math.round(220 - 190 * t);
  return `rgba(${r}, ${g}, ${b}, 0.8)`;
};

// The VTs to draw: the store's (cVTF's shared database), else (a VTF robot's database is private,
// not on the bus) each Track-Out that stored one, start -> end, its Q unknown.
CPT.vtsOf = function (scene) {
  if (scene.vts && scene.vts.length) return scene.vts;
  if (scene.arena.vt_db) return [];
  return (scene.trackouts || []).filter((t) => t.stored)
    .map((t) => ({ sx: t.start[0], sy: t.start[1], ex: t.end[0], ey: t.end[1], q: null }));
};

CPT.Painter = class {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.plumeCanvas = document.createElement("canvas");
    this.plumeKey = null;
  }

  // Fit the arena into the canvas (CSS size times devicePixelRatio), 0.35 m of margin around it.
  layout(arena) {
    const c = this.canvas;
    const ratio = window.devicePixelRatio || 1;
    const w = Math.max(200, c.clientWidth);
    const h = Math.round(w * (arena.y_m + 0.7) / (arena.x_m + 0.7));
    if (c.width !== Math.round(w * ratio) || c.height !== Math.round(h * ratio)) {
      c.width = Math.round(w * ratio);
      c.height = Math.round(h * ratio);
      c.style.height = h + "px";
    }
    this.scale = c.width / (arena.x_m + 0.7);
    this.ox = 0.35 * this.scale;
    this.oy = c.height - 0.35 * this.scale;
    this.px = ratio;
  }

  X(x) { return this.ox + x * this.scale; }
  Y(y) { return this.oy - y * this.scale; }

  draw(scene) {
    const ctx = this.ctx;
    const a = scene.arena;
    this.layout(a);
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = "#fbfbf8";
    ctx.fillRect(0, 0, this.canvas.width, this.canvas.height);
    this.drawFloor(a);
    if (scene.plume) this.drawPlume(scene.plume);
    if (scene.plume) this.drawWind(scene.plume.wind);
    this.drawWalls(a);
    this.drawPoints(a);
    this.drawVts(CPT.vtsOf(scene));
    this.drawTrackouts(scene.trackouts || [], scene.open || []);
    this.drawRobots(scene);
    return this.drawnRobots(scene);
  }

  drawFloor(a) {
    const ctx = this.ctx;
    ctx.strokeStyle = "#ecece6";
    ctx.lineWidth = 1 * this.px;
    ctx.beginPath();
    for (let x = 1; x < a.x_m; x++) { ctx.moveTo(this.X(x), this.Y(0)); ctx.lineTo(this.X(x), this.Y(a.y_m)); }
    for (let y = 1; y < a.y_m; y++) { ctx.moveTo(this.X(0), this.Y(y)); ctx.lineTo(this.X(a.x_m), this.Y(y)); }
    ctx.stroke();
    ctx.fillStyle = "#a0a098";
    ctx.font = `${10 * this.px}px sans-serif`;
    ctx.textAlign = "center";
    for (let x = 0; x <= a.x_m; x++) ctx.fillText(`${x} m`, this.X(x), this.Y(0) + 22 * this.px);
  }

  drawPlume(p) {
    // The grid goes into an offscreen canvas of nx x ny pixels, then is scaled (smoothed) over
    // the cells it covers; rebuilt only when the frame changes.
    const key = p.k + ":" + p.levels.length;
    if (key !== this.plumeKey) {
      const bytes = atob(p.levels);
      const img = new ImageData(p.nx, p.ny);
      for (let j = 0; j < p.ny; j++) {
        for (let i = 0; i < p.nx; i++) {
          const level = bytes.charCodeAt(j * p.nx + i);
          const o = ((p.ny - 1 - j) * p.nx + i) * 4; // row 0 of the image is the top (max y)
          img.data[o] = PLUME_LUT[level * 4];
          img.data[o + 1] = PLUME_LUT[level * 4 + 1];
          img.data[o + 2] = PLUME_LUT[level * 4 + 2];
          img.data[o + 3] = PLUME_LUT[level * 4 + 3];
        }
      }
      this.plumeCanvas.width = p.nx;
      this.plumeCanvas.height = p.ny;
      this.plumeCanvas.getContext("2d").putImageData(img, 0, 0);
      this.plumeKey = key;
    }
    const ctx = this.ctx;
    const x0 = p.x0 - p.cell / 2, y1 = p.y0 - p.cell / 2 + p.ny * p.cell;
    ctx.imageSmoothingEnabled = true;
    ctx.drawImage(this.plumeCanvas, this.X(x0), this.Y(y1), p.nx * p.cell * this.scale,
      p.ny * p.cell * this.scale);
  }

  drawWind(w) {
    const ctx = this.ctx;
    ctx.strokeStyle = "rgba(70, 110, 160, 0.55)";
    ctx.fillStyle = "rgba(70, 110, 160, 0.55)";
    ctx.lineWidth = 1.2 * this.px;
    const perMps = 0.4; // metres of arrow per m/s: the 0.5 m grid holds 1.1 m/s without overlap
    for (let j = 0; j < w.ny; j++) {
      for (let i = 0; i < w.nx; i++) {
        const u = w.u[j * w.nx + i], v = w.v[j * w.nx + i];
        const speed = Math.hypot(u, v);
        if (speed < 0.08) continue; // the still room: no arrow rather than a speck
        const len = Math.min(0.45, speed * perMps);
        const x = w.x0 + i * w.cell, y = w.y0 + j * w.cell;
        const ex = x + (u / speed) * len, ey = y + (v / speed) * len;
        ctx.beginPath();
        ctx.moveTo(this.X(x), this.Y(y));
        ctx.lineTo(this.X(ex), this.Y(ey));
        ctx.stroke();
        this.arrowHead(ex, ey, Math.atan2(v, u), Math.min(0.07, 0.35 * len));
      }
    }
  }

  arrowHead(x, y, theta, size) {
    const ctx = this.ctx;
    ctx.beginPath();
    ctx.moveTo(this.X(x), this.Y(y));
    ctx.lineTo(this.X(x - size * Math.cos(theta - 0.45)), this.Y(y - size * Math.sin(theta - 0.45)));
    ctx.lineTo(this.X(x - size * Math.cos(theta + 0.45)), this.Y(y - size * Math.sin(theta + 0.45)));
    ctx.closePath();
    ctx.fill();
  }

  drawWalls(a) {
    const ctx = this.ctx;
    ctx.strokeStyle = "#3c3c3c";
    ctx.lineWidth = 4 * this.px;
    ctx.strokeRect(this.X(0), this.Y(a.y_m), a.x_m * this.scale, a.y_m * this.scale);
    for (const jet of a.jets) {
      const [x, y] = jet.at;
      ctx.fillStyle = "#2b7bb9";
      ctx.strokeStyle = "#2b7bb9";
      if (jet.name === "fan") {
        // The fan head on its wall, and its axis.
        ctx.fillRect(this.X(x) - 5 * this.px, this.Y(y + 0.25), 10 * this.px, 0.5 * this.scale);
      } else {
        // A door or window: an opening in the wall.
        ctx.lineWidth = 7 * this.px;
        ctx.beginPath();
        ctx.moveTo(this.X(x - 0.5), this.Y(y));
        ctx.lineTo(this.X(x + 0.5), this.Y(y));
        ctx.stroke();
      }
      const ex = x + 0.45 * Math.cos(jet.axis_rad), ey = y + 0.45 * Math.sin(jet.axis_rad);
      ctx.lineWidth = 2 * this.px;
      ctx.beginPath();
      ctx.moveTo(this.X(x), this.Y(y));
      ctx.lineTo(this.X(ex), this.Y(ey));
      ctx.stroke();
      this.arrowHead(ex, ey, jet.axis_rad, 0.12);
      ctx.font = `${11 * this.px}px sans-serif`;
      ctx.textAlign = "left";
      ctx.fillText(jet.name, this.X(x) + 6 * this.px, this.Y(y) - 8 * this.px);
    }
  }

  drawPoints(a) {
    const ctx = this.ctx;
    const s = 0.09 * this.scale;
    ctx.lineWidth = 1.5 * this.px;
    for (const r of a.robots) {
      ctx.strokeStyle = "#6b6b6b";
      ctx.strokeRect(this.X(r.start[0]) - s, this.Y(r.start[1]) - s, 2 * s, 2 * s);
      ctx.strokeStyle = "#2ca02c";
      ctx.beginPath();
      ctx.arc(this.X(r.end[0]), this.Y(r.end[1]), s, 0, 2 * Math.PI);
      ctx.stroke();
    }
    // The source: a red disc with a ring.
    const [sx, sy] = a.source;
    ctx.fillStyle = "#c0392b";
    ctx.beginPath();
    ctx.arc(this.X(sx), this.Y(sy), 0.07 * this.scale, 0, 2 * Math.PI);
    ctx.fill();
    ctx.strokeStyle = "#c0392b";
    ctx.beginPath();
    ctx.arc(this.X(sx), this.Y(sy), 0.14 * this.scale, 0, 2 * Math.PI);
    ctx.stroke();
    ctx.font = `bold ${11 * this.px}px sans-serif`;
    ctx.textAlign = "left";
    ctx.fillText("source", this.X(sx) + 0.18 * this.scale, this.Y(sy) + 4 * this.px);
  }

  drawVts(vts) {
    if (!vts.length) return;
    const qs = vts.map((v) => v.q).filter((q) => q !== null && q !== undefined);
    const qMin = qs.length ? Math.min(...qs) : 0, qMax = qs.length ? Math.max(...qs) : 1;
    const ctx = this.ctx;
    ctx.lineWidth = 2 * this.px;
    for (const v of vts) {
      const colour = CPT.qColour(v.q, qMin, qMax);
      ctx.strokeStyle = colour;
      ctx.fillStyle = colour;
      ctx.beginPath();
      ctx.moveTo(this.X(v.sx), this.Y(v.sy));
      ctx.lineTo(this.X(v.ex), this.Y(v.ey));
      ctx.stroke();
      ctx.beginPath();
      ctx.arc(this.X(v.sx), this.Y(v.sy), 2.5 * this.px, 0, 2 * Math.PI);
      ctx.fill();
    }
  }

  drawTrackouts(done, open) {
    const ctx = this.ctx;
    ctx.lineWidth = 1.6 * this.px;
    for (const t of done) {
      const colour = CPT.OUTCOME_COLOURS[t.outcome] || "#555";
      ctx.strokeStyle = colour;
      ctx.fillStyle = colour;
      ctx.setLineDash([5 * this.px, 4 * this.px]);
      ctx.beginPath();
      ctx.moveTo(this.X(t.start[0]), this.Y(t.start[1]));
      ctx.lineTo(this.X(t.end[0]), this.Y(t.end[1]));
      ctx.stroke();
      ctx.setLineDash([]);
      // The heading chosen at the start (theta = psi_L + pi + beta).
      const hx = t.start[0] + 0.3 * Math.cos(t.heading_rad), hy = t.start[1] + 0.3 * Math.sin(t.heading_rad);
      ctx.beginPath();
      ctx.moveTo(this.X(t.start[0]), this.Y(t.start[1]));
      ctx.lineTo(this.X(hx), this.Y(hy));
      ctx.stroke();
      this.arrowHead(hx, hy, t.heading_rad, 0.08);
      // Outcome at the end: a filled dot for a re-contact, a cross for a failure.
      const ex = this.X(t.end[0]), ey = this.Y(t.end[1]), r = 4 * this.px;
      if (t.outcome === "success") {
        ctx.beginPath();
        ctx.arc(ex, ey, r, 0, 2 * Math.PI);
        ctx.fill();
      } else {
        ctx.beginPath();
        ctx.moveTo(ex - r, ey - r); ctx.lineTo(ex + r, ey + r);
        ctx.moveTo(ex + r, ey - r); ctx.lineTo(ex - r, ey + r);
        ctx.stroke();
      }
    }
    for (const o of open) {
      ctx.strokeStyle = CPT.BEHAVIOUR_COLOURS.track_out;
      ctx.fillStyle = CPT.BEHAVIOUR_COLOURS.track_out;
      ctx.lineWidth = 2.5 * this.px;
      ctx.beginPath();
      ctx.arc(this.X(o.start[0]), this.Y(o.start[1]), 6 * this.px, 0, 2 * Math.PI);
      ctx.stroke();
    }
  }

  drawRobots(scene) {
    const ctx = this.ctx;
    const ids = Object.keys(scene.robots).sort((a, b) => a - b);
    for (const id of ids) {
      const trail = (scene.trails || {})[id] || [];
      if (trail.length < 2) continue;
      ctx.strokeStyle = CPT.ROBOT_TRAIL_COLOURS[id % CPT.ROBOT_TRAIL_COLOURS.length];
      ctx.globalAlpha = 0.55;
      ctx.lineWidth = 1.5 * this.px;
      ctx.beginPath();
      ctx.moveTo(this.X(trail[0][0]), this.Y(trail[0][1]));
      for (const p of trail) ctx.lineTo(this.X(p[0]), this.Y(p[1]));
      ctx.stroke();
      ctx.globalAlpha = 1;
    }
    for (const id of ids) {
      const r = scene.robots[id];
      if (r.dropped) continue;
      const x = this.X(r.x), y = this.Y(r.y), rad = ROBOT_RADIUS_M * this.scale;
      ctx.fillStyle = CPT.BEHAVIOUR_COLOURS[r.behaviour] || "#777";
      ctx.strokeStyle = "#222";
      ctx.lineWidth = 1.5 * this.px;
      ctx.beginPath();
      ctx.arc(x, y, rad, 0, 2 * Math.PI);
      ctx.fill();
      ctx.stroke();
      ctx.strokeStyle = "#111";
      ctx.lineWidth = 2.5 * this.px;
      ctx.beginPath();
      ctx.moveTo(x, y);
      ctx.lineTo(x + rad * 1.5 * Math.cos(r.theta), y - rad * 1.5 * Math.sin(r.theta));
      ctx.stroke();
      ctx.fillStyle = "#fff";
      ctx.font = `bold ${10 * this.px}px sans-serif`;
      ctx.textAlign = "center";
      ctx.textBaseline = "middle";
      ctx.fillText(String(id), x, y);
      ctx.textBaseline = "alphabetic";
    }
  }

  // What was drawn where, for people and for tests: canvas pixels of each robot's centre.
  drawnRobots(scene) {
    const out = {};
    for (const [id, r] of Object.entries(scene.robots)) {
      if (!r.dropped) out[id] = [Math.round(this.X(r.x)), Math.round(this.Y(r.y))];
    }
    return out;
  }
};
