"""The viewer's page: HTML, CSS and script, with `__TITLE__`, `__META__` (the JSON header) and
`__DATA__` (the base64 gzip blob) filled in by `viewer.render_html`. Kept as a Python string so
the package needs no data files."""

TEMPLATE = r"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>__TITLE__</title>
<style>
body{background:#161616;color:#ddd;font:13px/1.35 system-ui,sans-serif;margin:10px}
h1{font-size:16px;margin:0 0 6px}
#wrap{display:flex;gap:14px;align-items:flex-start}
#side{min-width:230px}
#side table{border-collapse:collapse;margin:4px 0 10px}
#side td{padding:1px 6px 1px 0}
.p0{color:rgb(40,110,255);font-weight:bold}.p1{color:rgb(255,50,50);font-weight:bold}
#controls{margin-top:8px;display:flex;gap:10px;align-items:center}
#slider{flex:1;min-width:300px}
button,select{background:#333;color:#eee;border:1px solid #555;border-radius:3px;padding:2px 8px}
.key{color:#999;font-size:12px}
canvas{image-rendering:pixelated}
</style></head>
<body>
<h1 id="title">__TITLE__</h1>
<div id="wrap">
<canvas id="board" width="1" height="1"></canvas>
<div id="side">
<div id="result"></div>
<table>
<tr><td></td><td class="p0" id="n0"></td><td class="p1" id="n1"></td></tr>
<tr><td>resources</td><td id="r0"></td><td id="r1"></td></tr>
<tr><td>workers</td><td id="w0"></td><td id="w1"></td></tr>
<tr><td>military</td><td id="m0"></td><td id="m1"></td></tr>
<tr><td>buildings</td><td id="b0"></td><td id="b1"></td></tr>
<tr><td>units</td><td id="u0"></td><td id="u1"></td></tr>
</table>
<div id="cycle"></div>
<div id="mapname" class="key"></div>
<p class="key">arrows: white move, green harvest / return, violet produce, yellow attack;
the bar under a busy unit is its action's progress.<br>keys: &larr; &rarr; step (shift: 10),
space play / pause</p>
</div></div>
<div id="controls">
<button id="play" title="play / pause (space)">&#9654;</button>
<input type="range" id="slider" min="0" max="0" value="0" step="1">
<label>speed <select id="speed">
<option value="10">10</option><option value="25">25</option><option value="50" selected>50</option>
<option value="100">100</option><option value="250">250</option><option value="1000">1000</option>
</select> cycles/s</label>
</div>
<script id="meta" type="application/json">__META__</script>
<script id="data" type="application/octet-stream">__DATA__</script>
<script>
"use strict";
window.replay = {ready: false, error: null, draws: 0};
(async function () {
  const t0 = performance.now();
  const M = JSON.parse(document.getElementById("meta").textContent);
  const b64 = document.getElementById("data").textContent.trim();
  let bytes;
  if (typeof Uint8Array.fromBase64 === "function") {
    bytes = Uint8Array.fromBase64(b64);
  } else {
    const s = atob(b64);
    bytes = new Uint8Array(s.length);
    for (let i = 0; i < s.length; i++) bytes[i] = s.charCodeAt(i);
  }
  const inflated = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
  const I = new Int32Array(await new Response(inflated).arrayBuffer());
  const arr = (name) => { const [o, n] = M.index[name]; return I.subarray(o, o + n); };
  const col = (k) => ({s: arr(k + ".starts"), f: arr(k + ".frames"), v: arr(k + ".values")});
  const F = {};
  for (const k of M.fields) F[k] = col(k);
  const RES = col("res"), TIME = arr("time");
  // The value of column `c`, slot `s` at frame `fr`: its last change at or before `fr`.
  function at(c, s, fr) {
    let lo = c.s[s], hi = c.s[s + 1] - 1;
    if (hi < lo) return 0;
    while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (c.f[mid] <= fr) lo = mid; else hi = mid - 1; }
    return c.v[lo];
  }
  const W = M.width, H = M.height, cs = M.cellSize, C = M.colors;
  const canvas = document.getElementById("board");
  canvas.width = W * cs; canvas.height = H * cs;
  const ctx = canvas.getContext("2d", {willReadFrequently: true});
  // The terrain layer, drawn once.
  const bg = document.createElement("canvas");
  bg.width = W * cs; bg.height = H * cs;
  const g = bg.getContext("2d");
  g.fillStyle = C.background; g.fillRect(0, 0, W * cs, H * cs);
  for (let y = 0; y < H; y++) for (let x = 0; x < W; x++) {
    if (M.terrain[y * W + x]) { g.fillStyle = C.wall; g.fillRect(x * cs, y * cs, cs, cs); }
  }
  g.strokeStyle = C.grid; g.lineWidth = 1; g.beginPath();
  for (let x = 0; x <= W; x++) { g.moveTo(x * cs + 0.5, 0); g.lineTo(x * cs + 0.5, H * cs); }
  for (let y = 0; y <= H; y++) { g.moveTo(0, y * cs + 0.5); g.lineTo(W * cs, y * cs + 0.5); }
  g.stroke();

  const DX = [0, 1, 0, -1], DY = [-1, 0, 1, 0];
  const RESOURCE = 0, BASE = 1, BARRACKS = 2, WORKER = 3;
  const NONE = 0, MOVE = 1, HARVEST = 2, RETURN = 3, PRODUCE = 4, ATTACK = 5;
  const ACTION_COLOR = {1: C.move, 2: C.harvest, 3: C["return"], 4: C.produce, 5: C.attack};
  const ACTION_NAME = ["none", "move", "harvest", "return", "produce", "attack"];
  const owner = (o) => o === 0 ? C.player0 : (o === 1 ? C.player1 : C.neutral);
  // The hp bar of a unit at (x, y): the top strip of its cell, `fill` px of `w` in hp colour.
  function hpBar(x, y, hp, maxHp) {
    const w = cs - 4, h = Math.max(2, Math.floor(cs / 8));
    const fill = Math.round(w * Math.max(0, Math.min(hp, maxHp)) / Math.max(1, maxHp));
    return {x: x * cs + 2, y: y * cs + 1, w: w, h: h, fill: fill};
  }
  function glyph(t, x, y, own, ghost) {
    const pad = Math.max(2, Math.floor(cs / 8)) + (t === WORKER ? Math.floor(cs / 8) : 0);
    const x0 = x * cs + pad, y0 = y * cs + pad + 1, s = cs - 2 * pad;
    ctx.lineWidth = Math.max(1, Math.floor(cs / 12));
    ctx.strokeStyle = own;
    if (M.mobile[t]) {
      ctx.beginPath(); ctx.arc(x0 + s / 2, y0 + s / 2, s / 2, 0, 2 * Math.PI);
      if (!ghost) { ctx.fillStyle = M.typeColors[t]; ctx.fill(); }
      ctx.stroke();
    } else {
      if (!ghost) { ctx.fillStyle = M.typeColors[t]; ctx.fillRect(x0, y0, s, s); }
      ctx.strokeRect(x0, y0, s, s);
    }
    if (!ghost && cs >= 12) {
      ctx.fillStyle = "#111"; ctx.font = "bold " + Math.floor(s * 0.6) + "px sans-serif";
      ctx.textAlign = "center"; ctx.textBaseline = "middle";
      ctx.fillText(M.typeLetters[t], x0 + s / 2, y0 + s / 2 + 1);
    }
  }
  function arrow(x0, y0, x1, y1, color) {
    const ax = (x0 + 0.5) * cs, ay = (y0 + 0.5) * cs, bx = (x1 + 0.5) * cs, by = (y1 + 0.5) * cs;
    const a = Math.atan2(by - ay, bx - ax), hd = Math.max(4, cs / 4);
    ctx.strokeStyle = color; ctx.fillStyle = color; ctx.lineWidth = Math.max(1.5, cs / 14);
    ctx.beginPath(); ctx.moveTo(ax, ay); ctx.lineTo(bx, by); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(bx, by);
    ctx.lineTo(bx - hd * Math.cos(a - 0.45), by - hd * Math.sin(a - 0.45));
    ctx.lineTo(bx - hd * Math.cos(a + 0.45), by - hd * Math.sin(a + 0.45));
    ctx.closePath(); ctx.fill();
  }
  const el = (id) => document.getElementById(id);
  const slider = el("slider"), play = el("play"), speed = el("speed");
  slider.max = String(M.frames - 1);
  el("n0").textContent = M.agents[0]; el("n1").textContent = M.agents[1];
  el("result").innerHTML = "<b>" + M.result.replace(/&/g, "&amp;").replace(/</g, "&lt;") + "</b>";
  el("mapname").textContent = M.map + " (" + W + "\u00d7" + H + "), trace v" + M.version +
    (M.pending ? "" : " (no pending actions)");

  function draw(fr) {
    const t1 = performance.now();
    const cycle = TIME[fr];
    ctx.drawImage(bg, 0, 0);
    const units = [], arrows = [], counts = [[0, 0, 0, 0], [0, 0, 0, 0]];
    for (let s = 0; s < M.slots; s++) {
      if (!at(F.alive, s, fr)) continue;
      const u = {slot: s, type: at(F.unit_type, s, fr), owner: at(F.owner, s, fr),
                 x: at(F.x, s, fr), y: at(F.y, s, fr), hp: at(F.hp, s, fr),
                 resources: at(F.resources, s, fr)};
      if (M.pending) {
        u.busy = at(F.busy, s, fr);
        if (u.busy) {
          u.action = at(F.action_type, s, fr); u.dir = at(F.action_dir, s, fr);
          u.produce = at(F.action_produce_type, s, fr);
          u.tx = at(F.action_target_x, s, fr); u.ty = at(F.action_target_y, s, fr);
          u.start = at(F.action_start, s, fr); u.duration = at(F.action_duration, s, fr);
        }
      }
      units.push(u);
      if (u.owner === 0 || u.owner === 1) {
        const c = counts[u.owner];
        c[3]++;
        if (u.type === WORKER) c[0]++; else if (u.type === BASE || u.type === BARRACKS) c[2]++; else c[1]++;
      }
    }
    for (const u of units) {
      if (u.type === RESOURCE) {
        ctx.fillStyle = M.typeColors[RESOURCE];
        const p = Math.max(1, Math.floor(cs / 10));
        ctx.fillRect(u.x * cs + p, u.y * cs + p, cs - 2 * p, cs - 2 * p);
        if (cs >= 12) {
          ctx.fillStyle = "#fff"; ctx.font = Math.floor(cs * 0.42) + "px sans-serif";
          ctx.textAlign = "center"; ctx.textBaseline = "middle";
          ctx.fillText(String(u.resources), (u.x + 0.5) * cs, (u.y + 0.5) * cs);
        }
        continue;
      }
      glyph(u.type, u.x, u.y, owner(u.owner), false);
    }
    // Pending actions on top of every unit.
    for (const u of units) {
      if (!u.busy || u.action === NONE) continue;
      let tx, ty;
      if (u.action === ATTACK) { tx = u.tx; ty = u.ty; }
      else { tx = u.x + DX[u.dir]; ty = u.y + DY[u.dir]; }
      arrow(u.x, u.y, tx, ty, ACTION_COLOR[u.action]);
      if (u.action === PRODUCE) glyph(u.produce, tx, ty, owner(u.owner), true);
      const prog = u.duration > 0 ? Math.max(0, Math.min(1, (cycle - u.start) / u.duration)) : 1;
      ctx.fillStyle = ACTION_COLOR[u.action];
      ctx.fillRect(u.x * cs + 2, (u.y + 1) * cs - 3, Math.round((cs - 4) * prog), 2);
      arrows.push({slot: u.slot, kind: ACTION_NAME[u.action], from: [u.x, u.y], to: [tx, ty],
                   progress: prog});
    }
    // Hp bars and carried resources last: no arrow ever hides them.
    for (const u of units) {
      if (u.type === RESOURCE) continue;
      const b = hpBar(u.x, u.y, u.hp, M.maxHp[u.type]);
      ctx.fillStyle = C.hp_lost; ctx.fillRect(b.x, b.y, b.w, b.h);
      ctx.fillStyle = C.hp; ctx.fillRect(b.x, b.y, b.fill, b.h);
      if (u.resources > 0) {
        const q = Math.max(3, Math.floor(cs / 5));
        ctx.fillStyle = C.resource; ctx.fillRect((u.x + 1) * cs - q - 1, (u.y + 1) * cs - q - 1, q, q);
      }
    }
    const res = [at(RES, 0, fr), at(RES, 1, fr)];
    for (const p of [0, 1]) {
      el("r" + p).textContent = res[p]; el("w" + p).textContent = counts[p][0];
      el("m" + p).textContent = counts[p][1]; el("b" + p).textContent = counts[p][2];
      el("u" + p).textContent = counts[p][3];
    }
    el("cycle").textContent = "cycle " + cycle + " / " + TIME[M.frames - 1] +
      (M.maxCycles ? " (limit " + M.maxCycles + ")" : "");
    window.replay.draws++;
    window.replay.lastDraw = {frame: fr, cycle: cycle, units: units, arrows: arrows,
                              resources: res, counts: counts, ms: performance.now() - t1};
  }
  let frame = 0, playing = false, last = 0, acc = 0;
  function seek(fr) {
    frame = Math.max(0, Math.min(M.frames - 1, fr | 0));
    slider.value = String(frame);
    draw(frame);
    return window.replay.lastDraw;
  }
  function tick(now) {
    if (!playing) return;
    acc += (now - last) / 1000 * Number(speed.value); last = now;
    if (acc >= 1) {
      const n = Math.floor(acc); acc -= n;
      seek(frame + n);
      if (frame >= M.frames - 1) setPlaying(false);
    }
    if (playing) requestAnimationFrame(tick);
  }
  function setPlaying(on) {
    playing = on && frame < M.frames - 1;
    play.innerHTML = playing ? "&#10074;&#10074;" : "&#9654;";
    if (playing) { last = performance.now(); acc = 0; requestAnimationFrame(tick); }
  }
  slider.addEventListener("input", () => seek(Number(slider.value)));
  play.addEventListener("click", () => setPlaying(!playing));
  document.addEventListener("keydown", (e) => {
    if (e.key === "ArrowRight" || e.key === "ArrowLeft") {
      e.preventDefault();
      seek(frame + (e.key === "ArrowRight" ? 1 : -1) * (e.shiftKey ? 10 : 1));
    } else if (e.key === " ") { e.preventDefault(); setPlaying(!playing); }
  });
  Object.assign(window.replay, {seek: seek, hpBar: hpBar, cellSize: cs, frames: M.frames,
                                meta: M, setPlaying: setPlaying,
                                frame: () => frame, playing: () => playing});
  seek(0);
  window.replay.loadMs = performance.now() - t0;
  window.replay.ready = true;
})().catch((e) => { window.replay.error = String(e && e.stack || e); });
</script>
</body></html>
"""
