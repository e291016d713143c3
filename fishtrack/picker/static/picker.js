// fishtrack pick: the page. Plain JavaScript, no build step.
//
// Coordinates: image pixels, x right, y down, (0, 0) at the CENTRE of the top-left pixel.
// The frame is drawn with its pixel edges at screen  ox + u * s  (u = 0 .. width), so the
// centre of pixel i is at  ox + (i + 0.5) * s  and a screen point sx maps to
// x = (sx - ox) / s - 0.5, at any zoom s and pan (ox, oy).
//
// Never lose work: every change becomes a frame record that is POSTed at once. Unsent
// records wait in localStorage (per points file) and are re-sent until the server confirms,
// also after a reload, a closed tab or a restarted server on the same port.
// Undo / redo history lives in sessionStorage, so it survives a reload of the tab.
"use strict";

(function () {
  const TOKEN = new URLSearchParams(location.search).get("token") || "";
  // this tab's name for the server: one tab edits a points file at a time (a second is
  // read-only until the first is closed); sessionStorage keeps it over reloads of the tab
  const CLIENT = (() => {
    const fresh = () => `${Date.now().toString(36)}-${Math.random().toString(36).slice(2)}`;
    try {
      let id = sessionStorage.getItem("fishtrack:client");
      if (!id) { id = fresh(); sessionStorage.setItem("fishtrack:client", id); }
      return id;
    } catch (e) { return fresh(); }
  })();
  const HEARTBEAT_MS = 3000;
  const SLOTS = ["width1", "width2", "head", "tail"];
  const NAMES = { width1: "width point 1", width2: "width point 2", head: "head", tail: "tail" };
  const COLORS = { width1: "#37d6e6", width2: "#37d6e6", head: "#ff5a5a", tail: "#ffb02e" };
  const HIT_PX = 9;
  const $ = (id) => document.getElementById(id);
  const canvas = $("canvas"), ctx = canvas.getContext("2d");
  const mag = $("magnifier"), mctx = mag.getContext("2d");

  const S = {
    session: null, frames: [], idx: 0, records: new Map(), autoQuality: {},
    autoStatus: "", viewIdx: 0, selected: null, undo: [], redo: [], queue: [], seq: 0,
    sending: false, offline: false, fatal: null, fatalShort: "", retryMs: 300, view: { s: 1, ox: 0, oy: 0 },
    images: new Map(), magOn: true, overlays: true, mouse: null, drag: null, live: null, message: "",
    auto: new Map(), nSaved: 0, retryTimer: null,
  };

  // -- records ------------------------------------------------------------------
  const emptyRec = () => ({ width1: null, width2: null, head: null, tail: null, source: "manual", quality: null });
  const isEmpty = (r) => SLOTS.every((k) => !r[k]);
  const isComplete = (r) => SLOTS.every((k) => !!r[k]);
  const nextSlot = (r) => SLOTS.find((k) => !r[k]) || null;
  const samePt = (a, b) => (!a && !b) || (!!a && !!b && a[0] === b[0] && a[1] === b[1]);
  const recEqual = (a, b) => SLOTS.every((k) => samePt(a[k], b[k])) && a.source === b.source;
  const copyRec = (r) => JSON.parse(JSON.stringify(r));
  function withPoint(r, slot, xy) {
    const n = copyRec(r);
    n[slot] = xy ? [xy[0], xy[1]] : null;
    n.source = "manual";
    n.quality = isEmpty(n) ? null : 1;
    return n;
  }
  const frame = () => S.frames[S.idx];
  const getRec = (f) => S.records.get(f) || emptyRec();
  const isDone = (f) => { const r = getRec(f); return isComplete(r) && r.source === "manual"; };

  // -- storage ---------------------------------------------------------------------
  const key = (what) => `fishtrack:${what}:${S.session.points_id}`;
  function persistQueue() {
    if (S.fatalShort === "open in another tab") return;  // that tab's queue is the stored one now
    try { localStorage.setItem(key("queue"), JSON.stringify(S.queue)); } catch (e) { /* full: keep in memory */ }
  }
  function persistHistory() {
    try {
      sessionStorage.setItem(key("history"), JSON.stringify({ undo: S.undo, redo: S.redo }));
      sessionStorage.setItem(key("frame"), String(frame()));
    } catch (e) { /* history too large for sessionStorage: it stays in memory */ }
  }

  // -- server -------------------------------------------------------------------------
  async function api(path, options = {}) {
    options.headers = Object.assign({ "X-Fishtrack-Token": TOKEN, "X-Fishtrack-Client": CLIENT },
      options.headers || {});
    options.cache = "no-store";
    return fetch(path, options);
  }
  const imageUrl = (f, view) => `/api/frame/${f}.png?view=${view}&token=${encodeURIComponent(TOKEN)}`;

  function enqueue(f, rec) {
    S.queue = S.queue.filter((q) => q.frame !== f);  // the newest record of a frame wins
    S.queue.push({ frame: f, record: rec, id: `${Date.now()}-${++S.seq}` });
    persistQueue();
    showSaveStatus();
    flush();
  }

  function retryLater() {  // one retry timer, backing off to 3 s
    if (S.retryTimer) return;
    S.retryTimer = setTimeout(() => { S.retryTimer = null; flush(); }, S.retryMs);
    S.retryMs = Math.min(S.retryMs * 2, 3000);
  }

  async function flush() {
    if (S.sending || S.fatal) return;
    S.sending = true;
    showSaveStatus();
    try {
      while (S.queue.length) {
        const item = S.queue[0];
        let resp;
        try {
          resp = await api("/api/record", {
            method: "POST", headers: { "Content-Type": "application/json" },
            body: JSON.stringify({ frame: item.frame, record: item.record }),
            signal: AbortSignal.timeout(10000),  // a hung server counts as unreachable
          });
        } catch (e) {
          S.offline = true;
          retryLater();
          return;
        }
        if (resp.status === 403) {
          S.fatal = "The picker server stopped or restarted, so this page's token is no longer valid. " +
            "Your unsent changes are kept in this browser: open the new URL that `fishtrack pick` prints " +
            "(same --port) and they will be sent.";
          S.fatalShort = "server restarted";
          return;
        }
        if (resp.status === 409) {  // another tab took the session over (this one fell silent)
          const body = await resp.json().catch(() => ({}));
          otherTab(body.error);
          return;
        }
        if (resp.status >= 500) {  // the server could not write (disk full, ...): keep the change, retry
          const body = await resp.json().catch(() => ({}));
          showBanner(`not saved yet, retrying: ${body.error || resp.status}`);
          S.offline = true;
          retryLater();
          return;
        }
        if (S.offline) showBanner("");
        S.offline = false;
        S.retryMs = 300;
        const body = await resp.json().catch(() => ({}));
        if (!resp.ok) showBanner(`not saved (frame ${item.frame}): ${body.error || resp.status}`);
        else S.nSaved += 1;
        S.queue = S.queue.filter((q) => q.id !== item.id);
        persistQueue();
      }
    } finally {
      S.sending = false;
      showSaveStatus();
      render();
    }
  }

  async function pollState() {
    try {
      const resp = await api("/api/state");
      if (resp.ok) {
        const st = await resp.json();
        takeAuto(st);
        render();
      }
    } catch (e) { /* retry later */ }
    if (S.autoStatus === "running" || S.autoStatus === "not started") setTimeout(pollState, 2000);
  }

  function takeAuto(st) {
    S.autoQuality = st.auto_quality || {};
    S.autoStatus = st.auto_status;
    S.auto = new Map(Object.entries(st.auto || {}).map(([f, r]) => [Number(f), r]));
  }

  // Linear extrapolation of each point from the two nearest earlier frames that have it
  // (one earlier frame: it stays put): the page's copy of PickState.predict, so that
  // predictions follow every click at once, also while the server is unreachable.
  function predict(f) {
    const i = S.frames.indexOf(f);
    const out = emptyRec();
    let any = false;
    for (const k of SLOTS) {
      const known = [];
      for (let j = i - 1; j >= 0 && known.length < 2; j--) {
        const r = S.records.get(S.frames[j]);
        if (r && r[k]) known.push([S.frames[j], r[k]]);
      }
      if (!known.length) continue;
      const [f1, p1] = known[0];
      let xy = p1;
      if (known.length === 2) {
        const [f0, p0] = known[1];
        const t = (f - f1) / (f1 - f0);
        xy = [p1[0] + t * (p1[0] - p0[0]), p1[1] + t * (p1[1] - p0[1])];
      }
      out[k] = [Math.min(Math.max(xy[0], -0.5), S.session.width - 0.5), Math.min(Math.max(xy[1], -0.5), S.session.height - 0.5)];
      any = true;
    }
    return any ? out : null;
  }

  // -- changes (everything goes through commit, so everything can be undone) -----------------
  function applyRec(f, rec) {
    if (isEmpty(rec)) S.records.delete(f); else S.records.set(f, rec);
  }
  function otherTab(message) {
    S.fatal = message || "this points file is open in another picker tab; this tab is read-only";
    S.fatalShort = "open in another tab";
    document.body.dataset.readonly = "1";
    showSaveStatus();
  }
  function heartbeat() {  // tells the server this tab is still open
    if (S.fatal) return;
    api("/api/ping").then(async (resp) => {
      if (resp.status === 409) otherTab((await resp.json().catch(() => ({}))).error);
    }).catch(() => { /* unreachable: flush() says so */ });
  }
  function commit(f, after) {
    if (S.fatal) { say("not changed: " + S.fatalShort); return false; }
    const before = getRec(f);
    if (recEqual(before, after)) return false;
    S.undo.push({ frame: f, before, after });
    S.redo = [];
    applyRec(f, after);
    enqueue(f, after);
    persistHistory();
    render();
    return true;
  }
  function undo() {
    if (S.fatal) { say("not changed: " + S.fatalShort); return; }
    const c = S.undo.pop();
    if (!c) { say("nothing to undo"); return; }
    applyRec(c.frame, c.before);
    S.redo.push(c);
    enqueue(c.frame, c.before);
    if (c.frame !== frame()) goto(S.frames.indexOf(c.frame)); else render();
    persistHistory();
    say(`undone (frame ${c.frame})`);
  }
  function redo() {
    if (S.fatal) { say("not changed: " + S.fatalShort); return; }
    const c = S.redo.pop();
    if (!c) { say("nothing to redo"); return; }
    applyRec(c.frame, c.after);
    S.undo.push(c);
    enqueue(c.frame, c.after);
    if (c.frame !== frame()) goto(S.frames.indexOf(c.frame)); else render();
    persistHistory();
    say(`redone (frame ${c.frame})`);
  }

  function proposal(f) {
    const a = S.auto.get(f);
    if (a && SLOTS.some((k) => a[k])) return { kind: "auto", rec: a };
    const p = predict(f);
    return p ? { kind: "predicted", rec: p } : null;
  }

  function placeClick(xy) {
    const f = frame(), r = getRec(f);
    const slot = nextSlot(r);
    if (!slot) { say("all four points are placed: drag one to move it, Delete clears the selected one, F goes on"); return; }
    if (!onImage(xy)) { say("that click is off the image"); return; }
    commit(f, withPoint(r, slot, xy));
    S.selected = slot;
    if (slot === "tail" && isComplete(getRec(f))) advance();
  }

  function accept() {
    const f = frame(), r = getRec(f), p = proposal(f);
    if (r.source === "auto" && isComplete(r)) { commit(f, Object.assign(copyRec(r), { source: "manual", quality: 1 })); advance(); return; }
    if (isComplete(r)) { advance(); return; }
    if (!p) { say("no proposal for this frame: click the next point"); return; }
    let n = r;
    for (const k of SLOTS) if (!n[k] && p.rec[k]) n = withPoint(n, k, p.rec[k]);
    commit(f, n);
    if (isComplete(n)) advance();
  }

  function advance() {
    if (S.idx < S.frames.length - 1) goto(S.idx + 1);
    else say("that was the last selected frame; N finds any frame still without points");
  }

  function nudge(dx, dy) {
    const f = frame(), r = getRec(f);
    if (!S.selected || !r[S.selected]) { say("select a point first (click it, or Tab)"); return; }
    const p = r[S.selected];
    const xy = [p[0] + dx, p[1] + dy];
    if (!onImage(xy)) { say("that would move the point off the image"); return; }
    commit(f, withPoint(r, S.selected, xy));
  }

  function clearSelected() {
    const f = frame(), r = getRec(f);
    let slot = S.selected && r[S.selected] ? S.selected : null;
    if (!slot) slot = [...SLOTS].reverse().find((k) => r[k]) || null;
    if (!slot) { say("no point to clear"); return; }
    commit(f, withPoint(r, slot, null));
    S.selected = null;
    say(`cleared ${NAMES[slot]}`);
  }

  function copyPrevious() {
    const f = frame();
    for (let i = S.idx - 1; i >= 0; i--) {
      const src = S.records.get(S.frames[i]);
      if (src && !isEmpty(src)) {
        const n = copyRec(src);
        n.source = "manual"; n.quality = 1;
        commit(f, n);
        say(`copied the points of frame ${S.frames[i]}`);
        return;
      }
    }
    say("no earlier frame has points to copy");
  }

  // -- navigation ------------------------------------------------------------------
  function goto(i) {
    if (i < 0 || !S.frames.length) return;
    S.idx = Math.min(Math.max(i, 0), S.frames.length - 1);
    S.selected = null;
    S.live = null;
    persistHistory();
    follow();
    // prefetch the next frames in the current view (not the previous one: the server decodes
    // in order from the start, so stepping back is the slow direction; it is cached once seen)
    for (const d of [1, 2]) {
      const j = S.idx + d;
      if (j >= 0 && j < S.frames.length) getImage(S.frames[j], view());
    }
    render();
  }
  // When the fish (its points, else the proposal) would be off screen on the new frame,
  // pan to centre it, keeping the zoom.
  function follow() {
    const r = getRec(frame()), p = proposal(frame());
    const pts = SLOTS.map((k) => r[k] || (p && p.rec[k])).filter(Boolean);
    if (!pts.length) return;
    const cx = pts.reduce((a, q) => a + q[0], 0) / pts.length, cy = pts.reduce((a, q) => a + q[1], 0) / pts.length;
    const [sx, sy] = toScr(cx, cy);
    const w = canvas.clientWidth, h = canvas.clientHeight;
    if (sx < 0.1 * w || sx > 0.9 * w || sy < 0.1 * h || sy > 0.9 * h) {
      S.view.ox += w / 2 - sx;
      S.view.oy += h / 2 - sy;
    }
  }

  function nextWhere(pred, what) {
    const n = S.frames.length;
    for (let d = 1; d <= n; d++) {
      const j = (S.idx + d) % n;
      if (pred(S.frames[j])) { goto(j); return; }
    }
    say(`no frame ${what}`);
  }
  const autoQuality = (f) => {
    const r = S.records.get(f);
    if (r && r.source === "auto") return r.quality;  // a row loaded from an automatic points file
    return S.autoQuality[String(f)];
  };
  const lowQuality = (f) => {
    const q = autoQuality(f);
    return q !== undefined && q !== null && q < S.session.low_quality;
  };

  // -- view -----------------------------------------------------------------------------
  const view = () => S.session.views[S.viewIdx];
  function getImage(f, v) {
    const k = `${f}|${v}`;
    let img = S.images.get(k);
    if (img) { S.images.delete(k); S.images.set(k, img); return img; }  // LRU order
    img = new Image();
    img.onload = () => { if (f === frame() && v === view()) render(); };
    img.onerror = () => { img.failed = true; if (f === frame()) render(); };
    img.src = imageUrl(f, v);
    S.images.set(k, img);
    while (S.images.size > 48) S.images.delete(S.images.keys().next().value);
    return img;
  }
  function fit() {
    const w = canvas.clientWidth, h = canvas.clientHeight;
    const W = S.session.width, H = S.session.height;
    const s = Math.min(w / W, h / H) * 0.96;
    S.view = { s, ox: (w - W * s) / 2, oy: (h - H * s) / 2 };
    render();
  }
  const toImg = (sx, sy) => [(sx - S.view.ox) / S.view.s - 0.5, (sy - S.view.oy) / S.view.s - 0.5];
  const toScr = (x, y) => [S.view.ox + (x + 0.5) * S.view.s, S.view.oy + (y + 0.5) * S.view.s];
  const onImage = (xy) => xy[0] >= -0.5 && xy[1] >= -0.5 && xy[0] <= S.session.width - 0.5 && xy[1] <= S.session.height - 0.5;

  function resize() {
    const dpr = window.devicePixelRatio || 1;
    canvas.width = Math.round(canvas.clientWidth * dpr);
    canvas.height = Math.round(canvas.clientHeight * dpr);
    render();
  }

  // -- drawing ------------------------------------------------------------------------
  function drawMarkers(c, rec, map, { hollow = false, selected = null, label = "" } = {}) {
    const pt = (k) => rec[k] && map(rec[k][0], rec[k][1]);
    c.save();
    c.lineWidth = 1.5;
    if (rec.width1 && rec.width2) {  // the line across the fattest part, and its midpoint
      const a = pt("width1"), b = pt("width2");
      c.strokeStyle = COLORS.width1;
      c.setLineDash(hollow ? [4, 3] : []);
      c.beginPath(); c.moveTo(a[0], a[1]); c.lineTo(b[0], b[1]); c.stroke();
      const m = [(a[0] + b[0]) / 2, (a[1] + b[1]) / 2];
      c.fillStyle = COLORS.width1;
      c.beginPath(); c.arc(m[0], m[1], 2.5, 0, 2 * Math.PI); c.fill();
      const mid = m;
      c.strokeStyle = "#ffffffa0";
      for (const k of ["head", "tail"]) {
        const p = pt(k);
        if (p) { c.beginPath(); c.moveTo(mid[0], mid[1]); c.lineTo(p[0], p[1]); c.stroke(); }
      }
    }
    c.setLineDash([]);
    for (const k of SLOTS) {
      const p = pt(k);
      if (!p) continue;
      c.strokeStyle = COLORS[k];
      c.fillStyle = COLORS[k];
      if (k.startsWith("width")) {  // a cross, centred exactly on the point
        c.beginPath(); c.moveTo(p[0] - 6, p[1]); c.lineTo(p[0] + 6, p[1]);
        c.moveTo(p[0], p[1] - 6); c.lineTo(p[0], p[1] + 6); c.stroke();
      } else if (hollow) {
        c.beginPath(); c.arc(p[0], p[1], 5, 0, 2 * Math.PI); c.stroke();
      } else {
        c.beginPath(); c.arc(p[0], p[1], 4, 0, 2 * Math.PI); c.fill();
      }
      if (hollow) { c.beginPath(); c.arc(p[0], p[1], 8, 0, 2 * Math.PI); c.setLineDash([2, 2]); c.stroke(); c.setLineDash([]); }
      if (k === selected) {
        c.strokeStyle = "#fff"; c.lineWidth = 2;
        c.beginPath(); c.arc(p[0], p[1], 10, 0, 2 * Math.PI); c.stroke(); c.lineWidth = 1.5;
      }
      if (label) { c.font = "11px sans-serif"; c.fillText(label, p[0] + 9, p[1] - 7); }
    }
    c.restore();
  }

  function render() {
    if (!S.session) return;
    const dpr = window.devicePixelRatio || 1;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.fillStyle = "#111";
    ctx.fillRect(0, 0, canvas.clientWidth, canvas.clientHeight);
    const f = frame(), img = getImage(f, view());
    const { s, ox, oy } = S.view;
    if (img.complete && img.naturalWidth) {
      ctx.imageSmoothingEnabled = s < 1;
      ctx.drawImage(img, ox, oy, S.session.width * s, S.session.height * s);
    } else {
      ctx.fillStyle = "#888"; ctx.font = "16px sans-serif";
      ctx.fillText(img.failed ? `could not load frame ${f} (${view()})`
        : `loading frame ${f}${view() === "background" ? " (the first background view computes the background)" : ""}…`, 20, 30);
    }
    const rec = S.live || getRec(f);
    const p = S.overlays ? proposal(f) : null;
    if (p && !isComplete(rec)) {
      const missing = emptyRec();
      for (const k of SLOTS) if (!rec[k] && p.rec[k]) missing[k] = p.rec[k];
      drawMarkers(ctx, missing, toScr, { hollow: true, label: p.kind === "auto" ? "auto" : "pred" });
    }
    if (S.overlays) drawMarkers(ctx, rec, toScr, { selected: S.selected, hollow: rec.source === "auto" });
    renderMagnifier(img, rec);
    renderText();
  }

  function renderMagnifier(img, rec) {
    if (!S.magOn || !S.mouse || S.drag && S.drag.mode === "pan" && S.drag.moved) { mag.style.display = "none"; return; }
    const size = 180, half = size / 2;
    const [mx, my] = [S.mouse.x, S.mouse.y];
    const [xi, yi] = toImg(mx, my);
    const z = Math.max(S.view.s * 4, 12);  // screen px per image px in the magnifier
    let left = mx + 24, top = my + 24;
    if (left + size > canvas.clientWidth) left = mx - 24 - size;
    if (top + size > canvas.clientHeight) top = my - 24 - size;
    mag.style.left = `${left}px`; mag.style.top = `${top}px`; mag.style.display = "block";
    mctx.setTransform(1, 0, 0, 1, 0, 0);
    mctx.fillStyle = "#000"; mctx.fillRect(0, 0, size, size);
    if (img.complete && img.naturalWidth) {
      mctx.imageSmoothingEnabled = false;
      // pixel edges of the image are at u = x + 0.5 in drawImage's source coordinates
      const u0 = xi + 0.5 - half / z, v0 = yi + 0.5 - half / z;
      mctx.drawImage(img, 0, 0, S.session.width, S.session.height,
        -u0 * z, -v0 * z, S.session.width * z, S.session.height * z);
    }
    const mmap = (x, y) => [half + (x - xi) * z, half + (y - yi) * z];
    const p = S.overlays ? proposal(frame()) : null;
    if (p && !isComplete(rec)) {
      const missing = emptyRec();
      for (const k of SLOTS) if (!rec[k] && p.rec[k]) missing[k] = p.rec[k];
      drawMarkers(mctx, missing, mmap, { hollow: true });
    }
    if (S.overlays) drawMarkers(mctx, rec, mmap, { selected: S.selected });
    mctx.strokeStyle = "#ff0"; mctx.lineWidth = 1;
    mctx.beginPath(); mctx.moveTo(half, 0); mctx.lineTo(half, half - 5); mctx.moveTo(half, half + 5); mctx.lineTo(half, size);
    mctx.moveTo(0, half); mctx.lineTo(half - 5, half); mctx.moveTo(half + 5, half); mctx.lineTo(size, half); mctx.stroke();
    const slot = nextSlot(getRec(frame()));
    mctx.fillStyle = "#000a"; mctx.fillRect(0, size - 18, size, 18);
    mctx.fillStyle = slot ? COLORS[slot] : "#9f9"; mctx.font = "12px sans-serif";
    mctx.fillText(`${slot ? "next: " + NAMES[slot] : "all placed"}  (${xi.toFixed(1)}, ${yi.toFixed(1)})`, 5, size - 5);
  }

  function renderText() {
    const f = frame(), r = getRec(f), slot = nextSlot(r);
    $("frame-label").textContent = `frame ${f} (${S.idx + 1} of ${S.frames.length})`;
    $("view-label").textContent = `view: ${view()}`;
    const done = S.frames.filter(isDone).length;
    $("progress").textContent = `${done} / ${S.frames.length} frames done`;
    const pt = $("prompt-text");
    pt.textContent = "";
    $("message").textContent = S.message;
    if (slot) {
      pt.append("Next: click ");
      const b = document.createElement("b");
      b.textContent = NAMES[slot].toUpperCase();
      b.style.background = COLORS[slot];
      pt.append(b, " — " + S.session.slot_labels[slot].replace(/^[^(]*\(?/, "").replace(/\)$/, ""));
    } else if (r.source === "auto") {
      pt.textContent = "Points from the automatic file: Space accepts them, drag to correct.";
    } else {
      pt.textContent = "All four points placed. Space / F: next frame; drag a point to adjust.";
    }
    const p = proposal(f);
    let assist = "";
    if (p && slot) assist = p.kind === "auto" ? "auto proposal shown: Space accepts, drag corrects" : "prediction from earlier frames shown: Space accepts, drag corrects";
    if (S.autoStatus === "running") assist += "  (finding auto proposals…)";
    else if (/^(failed|unavailable)/.test(S.autoStatus || "")) assist += `  (no auto proposals: ${S.autoStatus})`;
    if (lowQuality(f)) assist += `  ⚠ low auto quality (${(+autoQuality(f)).toFixed(2)}): check this frame`;
    $("assist-text").textContent = assist;
    showSaveStatus();
    renderStrip();
  }

  function renderStrip() {
    const strip = $("strip");
    if (strip.children.length !== S.frames.length) {
      strip.textContent = "";
      S.frames.forEach((f, i) => {
        const d = document.createElement("div");
        d.title = `frame ${f}`;
        d.addEventListener("click", () => goto(i));
        strip.appendChild(d);
      });
    }
    S.frames.forEach((f, i) => {
      const r = getRec(f);
      const cls = [isDone(f) ? "done" : r.source === "auto" && !isEmpty(r) ? "auto" : !isEmpty(r) ? "partial" : ""];
      if (lowQuality(f)) cls.push("low");
      if (i === S.idx) cls.push("current");
      strip.children[i].className = cls.join(" ");
    });
  }

  function showSaveStatus() {
    const el = $("save-status");
    const n = S.queue.length;
    if (S.fatal) { el.className = "unsaved"; el.textContent = `${n} unsaved · ${S.fatalShort}`; showBanner(S.fatal); return; }
    if (n && S.offline) { el.className = "unsaved"; el.textContent = `${n} unsaved · retrying`; el.title = "the server is unreachable; changes wait in this browser and are sent when it is back"; return; }
    if (n || S.sending) { el.className = "saving"; el.textContent = "saving…"; return; }
    el.className = "saved"; el.textContent = "saved";
  }
  function showBanner(text) { const b = $("banner"); b.textContent = text; b.hidden = !text; }
  let sayTimer = null;
  function say(text) {
    S.message = text;
    clearTimeout(sayTimer);
    sayTimer = setTimeout(() => { S.message = ""; renderText(); }, 2500);
    renderText();
  }

  // -- mouse ------------------------------------------------------------------------------
  function mousePos(e) {
    const r = canvas.getBoundingClientRect();
    return { x: e.clientX - r.left, y: e.clientY - r.top };
  }
  function hitTest(m) {
    const f = frame(), rec = getRec(f);
    let best = null, bestD = HIT_PX;
    for (const k of SLOTS) {
      if (!rec[k]) continue;
      const p = toScr(rec[k][0], rec[k][1]);
      const d = Math.hypot(p[0] - m.x, p[1] - m.y);
      if (d < bestD) { best = { mode: "point", slot: k }; bestD = d; }
    }
    if (best) return best;
    const p = proposal(f);
    if (p && !isComplete(rec)) {
      for (const k of SLOTS) {
        if (rec[k] || !p.rec[k]) continue;
        const q = toScr(p.rec[k][0], p.rec[k][1]);
        const d = Math.hypot(q[0] - m.x, q[1] - m.y);
        if (d < bestD) { best = { mode: "proposal", slot: k }; bestD = d; }
      }
    }
    return best;
  }
  canvas.addEventListener("mousedown", (e) => {
    if (e.button !== 0 && e.button !== 1) return;
    e.preventDefault();
    canvas.focus();
    const m = mousePos(e);
    const hit = e.button === 0 ? hitTest(m) : null;
    S.drag = Object.assign({ mode: "pan", start: m, ox0: S.view.ox, oy0: S.view.oy, moved: false, button: e.button,
      before: getRec(frame()) }, hit || {});
    if (hit && hit.mode === "point") { S.selected = hit.slot; render(); }
  });
  window.addEventListener("mousemove", (e) => {
    const m = mousePos(e);
    const inside = m.x >= 0 && m.y >= 0 && m.x < canvas.clientWidth && m.y < canvas.clientHeight;
    S.mouse = inside || S.drag ? m : null;
    const d = S.drag;
    if (d) {
      const dx = m.x - d.start.x, dy = m.y - d.start.y;
      if (Math.hypot(dx, dy) > 3) d.moved = true;
      if (d.mode === "pan" && d.moved) {
        S.view.ox = d.ox0 + dx; S.view.oy = d.oy0 + dy;
        canvas.classList.add("panning");
      } else if (d.moved && (d.mode === "point" || d.mode === "proposal")) {
        let base = d.before;
        if (d.mode === "proposal") {  // dragging a proposal accepts it with this point corrected
          const p = proposal(frame());
          for (const k of SLOTS) if (!base[k] && p && p.rec[k]) base = withPoint(base, k, p.rec[k]);
        }
        const xy = toImg(m.x, m.y);
        xy[0] = Math.min(Math.max(xy[0], -0.5), S.session.width - 0.5);
        xy[1] = Math.min(Math.max(xy[1], -0.5), S.session.height - 0.5);
        S.live = withPoint(base, d.slot, xy);
        S.selected = d.slot;
      }
    }
    render();
  });
  window.addEventListener("mouseup", (e) => {
    const d = S.drag;
    if (!d) return;
    S.drag = null;
    canvas.classList.remove("panning");
    if ((d.mode === "point" || d.mode === "proposal") && d.moved && S.live) {
      const live = S.live;
      S.live = null;
      commit(frame(), live);
      return;
    }
    S.live = null;
    // a click (no drag) places the next point, also on top of a placed one; on a finished
    // frame a click on a point only selects it (for the arrow keys and Delete)
    const finished = isComplete(getRec(frame()));
    if (!d.moved && d.button === 0 && !(d.mode === "point" && finished)) placeClick(toImg(d.start.x, d.start.y));
    render();
  });
  canvas.addEventListener("mouseleave", () => { if (!S.drag) { S.mouse = null; render(); } });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    const m = mousePos(e);
    const s0 = S.view.s;
    const s1 = Math.min(Math.max(s0 * Math.exp(-e.deltaY * 0.0015), 0.05), 64);
    // keep the image point under the cursor where it is
    S.view.ox = m.x - (m.x - S.view.ox) * (s1 / s0);
    S.view.oy = m.y - (m.y - S.view.oy) * (s1 / s0);
    S.view.s = s1;
    S.mouse = m;
    render();
  }, { passive: false });
  canvas.addEventListener("contextmenu", (e) => e.preventDefault());

  // -- keyboard -----------------------------------------------------------------------
  window.addEventListener("keydown", (e) => {
    if (!S.session) return;
    const help = $("help");
    const k = e.key, ctrl = e.ctrlKey || e.metaKey;
    if (k === "?" || (k === "Escape" && !help.hidden)) { help.hidden = !help.hidden || k === "Escape"; e.preventDefault(); return; }
    if (!help.hidden) return;
    let handled = true;
    const lower = k.length === 1 ? k.toLowerCase() : k;
    if (ctrl && lower === "z") { if (e.shiftKey) redo(); else undo(); }
    else if (ctrl && lower === "y") redo();
    else if (ctrl) handled = false;  // leave the browser's own shortcuts alone
    else if (k === " " || k === "Enter") accept();
    else if (lower === "z") { if (e.shiftKey) redo(); else undo(); }
    else if (lower === "f") goto(S.idx + (e.shiftKey ? 10 : 1));
    else if (lower === "b") goto(Math.max(S.idx - (e.shiftKey ? 10 : 1), 0));
    else if (lower === "n") nextWhere((f) => !isDone(f), "left without all four points");
    else if (lower === "q") nextWhere((f) => lowQuality(f) && !isDone(f), "with low auto quality left to check");
    else if (lower === "c") copyPrevious();
    else if (lower === "e") { S.viewIdx = (S.viewIdx + 1) % S.session.views.length; say(`view: ${view()}`); render(); }
    else if (lower === "m") { S.magOn = !S.magOn; render(); }
    else if (lower === "h") { S.overlays = !S.overlays; say(S.overlays ? "points shown" : "points hidden (H shows them)"); render(); }
    else if (k === "0") fit();
    else if (k === "Delete" || k === "Backspace") clearSelected();
    else if (k === "Escape") { S.selected = null; render(); }
    else if (k === "Tab") {
      const placed = SLOTS.filter((s) => getRec(frame())[s]);
      if (placed.length) S.selected = placed[(placed.indexOf(S.selected) + 1) % placed.length];
      render();
    } else if (k.startsWith("Arrow")) {
      const step = e.shiftKey ? 5 : 0.5;
      const [dx, dy] = { ArrowLeft: [-step, 0], ArrowRight: [step, 0], ArrowUp: [0, -step], ArrowDown: [0, step] }[k];
      nudge(dx, dy);
    } else handled = false;
    if (handled) e.preventDefault();
  });
  $("help-button").addEventListener("click", (e) => { $("help").hidden = false; e.currentTarget.blur(); });
  $("help").addEventListener("click", () => { $("help").hidden = true; canvas.focus(); });
  window.addEventListener("resize", resize);
  new ResizeObserver(() => resize()).observe($("stage"));
  window.addEventListener("beforeunload", (e) => {
    if (S.queue.length) { e.preventDefault(); e.returnValue = ""; }  // they are kept in localStorage anyway
  });

  // -- start --------------------------------------------------------------------------
  async function start() {
    let session = null;
    while (!session) {
      try {
        const resp = await api("/api/session");
        if (resp.status === 403) { showBanner("This address lacks the picker's token: open the full URL that `fishtrack pick` printed."); return; }
        if (resp.status === 409) {  // open in another tab: wait, read-only, until that one is closed
          document.body.dataset.readonly = "1";
          showBanner((await resp.json().catch(() => ({}))).error || "open in another picker tab");
          await new Promise((r) => setTimeout(r, HEARTBEAT_MS));
          continue;
        }
        session = await resp.json();
      } catch (e) {
        showBanner("cannot reach the picker server; retrying…");
        await new Promise((r) => setTimeout(r, 1000));
      }
    }
    showBanner("");
    delete document.body.dataset.readonly;
    S.session = session;
    S.frames = session.frames;
    $("video-name").textContent = session.video_name;
    document.title = `pick ${session.video_name}`;
    try { S.queue = JSON.parse(localStorage.getItem(key("queue")) || "[]"); } catch (e) { S.queue = []; }
    try {
      const h = JSON.parse(sessionStorage.getItem(key("history")) || "null");
      if (h) { S.undo = h.undo || []; S.redo = h.redo || []; }
    } catch (e) { /* no history */ }
    await flush();  // changes a previous page could not send go first
    const resp = await api("/api/state");
    const st = await resp.json();
    S.records = new Map(Object.entries(st.records).map(([f, r]) => [Number(f), r]));
    for (const q of S.queue) applyRec(q.frame, q.record);  // still unsent: show them anyway
    takeAuto(st);
    const saved = sessionStorage.getItem(key("frame"));
    let idx = saved === null ? -1 : S.frames.indexOf(Number(saved));
    if (idx < 0) idx = S.frames.findIndex((f) => !isDone(f));
    if (idx < 0) idx = S.frames.length - 1;
    S.idx = idx;
    resize();
    fit();
    goto(idx);
    canvas.focus();
    pollState();
    setInterval(heartbeat, HEARTBEAT_MS);
    document.body.dataset.ready = "1";
  }

  // for tests and the curious: the state and the coordinate maps
  const imageLoaded = () => { const img = getImage(frame(), view()); return img.complete && img.naturalWidth > 0; };
  window.fishtrackPicker = { S, toImg, toScr, getRec, frame: () => frame(), flush, render, imageLoaded };
  start();
})();
