// softtip live: the page's script. The scene is meshcat's viewer (MeshCat.Viewer, from the meshcat wheel);
// the server pushes its commands over the websocket as length-prefixed msgpack blobs, and a JSON message
// per frame with the readout and the new chart points. The controls POST /control. Nothing is loaded
// from anywhere but this server, and every request carries the session's token.
(function () {
  "use strict";
  const cfg = JSON.parse(document.getElementById("softtip-config").textContent);
  const token = cfg.token;
  const $ = (id) => document.getElementById(id);
  const state = { frames: 0, messages: 0, scene_commands: 0, last: null, epoch: null, connected: false };
  window.softtip = state; // read by the browser test (tests/test_live_browser.py)

  // --- the scene -------------------------------------------------------------------------------------
  const pane = $("meshcat-pane");
  const viewer = new MeshCat.Viewer(pane);
  state.viewer = viewer;
  // meshcat sizes its canvas to the window's height; here the scene has its own pane (charts below it)
  const fitScene = () => viewer.set_3d_pane_size(pane.clientWidth, pane.clientHeight);
  window.addEventListener("resize", fitScene);
  fitScene();
  function handleBundle(buf) {
    const bytes = new Uint8Array(buf);
    const view = new DataView(buf);
    let off = 0;
    while (off + 4 <= bytes.length) {
      const n = view.getUint32(off, true);
      off += 4;
      viewer.handle_command_bytearray(bytes.slice(off, off + n)); // a copy: msgpack's typed arrays start at 0
      off += n;
      state.scene_commands += 1;
    }
  }

  // --- the strip charts ------------------------------------------------------------------------------
  const SPAN = cfg.chart_span || 10;
  function niceStep(range, count) {
    const raw = range / Math.max(1, count);
    const mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const f = raw / mag;
    return (f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10) * mag;
  }
  class StripChart {
    constructor(canvas, title, series) {
      this.canvas = canvas;
      this.title = title;
      this.series = series; // [{label, color, dash, index}]
      this.t = [];
      this.y = series.map(() => []);
      this.ctx = canvas.getContext("2d");
      this.resize();
    }
    resize() {
      const ratio = window.devicePixelRatio || 1;
      const r = this.canvas.getBoundingClientRect();
      this.w = Math.max(100, Math.round(r.width)); this.h = Math.max(80, Math.round(r.height));
      this.canvas.width = this.w * ratio; this.canvas.height = this.h * ratio;
      this.ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
    }
    clear() { this.t = []; this.y = this.series.map(() => []); }
    push(points) {
      for (const p of points) {
        this.t.push(p[0]);
        this.series.forEach((s, i) => this.y[i].push(p[s.index]));
      }
      if (this.t.length) {
        const t0 = this.t[this.t.length - 1] - SPAN;
        let cut = 0;
        while (cut < this.t.length && this.t[cut] < t0) cut++;
        if (cut) { this.t.splice(0, cut); this.y.forEach((a) => a.splice(0, cut)); }
      }
    }
    draw() {
      const c = this.ctx, W = this.w, H = this.h;
      const L = 46, R = 8, T = 20, B = 26;
      c.clearRect(0, 0, W, H);
      c.font = "11px system-ui, sans-serif";
      const tmax = this.t.length ? Math.max(SPAN, this.t[this.t.length - 1]) : SPAN;
      const tmin = tmax - SPAN;
      let lo = Infinity, hi = -Infinity;
      for (const a of this.y) for (const v of a) if (v !== null && isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
      if (!isFinite(lo)) { lo = 0; hi = 1; }
      if (hi - lo < 0.05) { const m = 0.5 * (hi + lo); lo = m - 0.05; hi = m + 0.05; }
      const pad = 0.08 * (hi - lo); lo -= pad; hi += pad;
      const X = (t) => L + (t - tmin) / SPAN * (W - L - R);
      const Y = (v) => T + (hi - v) / (hi - lo) * (H - T - B);
      // grid and ticks
      c.strokeStyle = "#e6e9ef"; c.fillStyle = "#5b6575"; c.lineWidth = 1;
      const ys = niceStep(hi - lo, 4);
      c.textAlign = "right"; c.textBaseline = "middle";
      for (let v = Math.ceil(lo / ys) * ys; v <= hi; v += ys) {
        c.beginPath(); c.moveTo(L, Y(v)); c.lineTo(W - R, Y(v)); c.stroke();
        c.fillText(Math.abs(v) < 1e-12 ? "0" : v.toFixed(ys < 0.1 ? 2 : 1), L - 4, Y(v));
      }
      c.textAlign = "center"; c.textBaseline = "top";
      for (let t = Math.ceil(tmin / 2) * 2; t <= tmax + 1e-9; t += 2) {
        c.beginPath(); c.moveTo(X(t), T); c.lineTo(X(t), H - B); c.stroke();
        c.fillText(t.toFixed(0), X(t), H - B + 3);
      }
      c.strokeStyle = "#9aa3b2";
      c.strokeRect(L, T, W - L - R, H - T - B);
      c.fillStyle = "#2c3543";
      c.fillText("t [s]", W - R - 14, H - 12);
      c.save(); c.translate(10, T + (H - T - B) / 2); c.rotate(-Math.PI / 2); c.textBaseline = "middle";
      c.fillText(this.title, 0, 0); c.restore();
      // series
      c.save(); c.beginPath(); c.rect(L, T, W - L - R, H - T - B); c.clip();
      this.series.forEach((s, i) => {
        c.strokeStyle = s.color; c.lineWidth = s.width || 1.6; c.setLineDash(s.dash || []);
        c.beginPath();
        let pen = false;
        const a = this.y[i];
        for (let k = 0; k < a.length; k++) {
          const v = a[k];
          if (v === null || !isFinite(v)) { pen = false; continue; }
          if (pen) c.lineTo(X(this.t[k]), Y(v)); else { c.moveTo(X(this.t[k]), Y(v)); pen = true; }
        }
        c.stroke();
      });
      c.restore(); c.setLineDash([]);
      // legend
      let x = L + 2;
      c.textAlign = "left"; c.textBaseline = "middle";
      for (const s of this.series) {
        c.strokeStyle = s.color; c.lineWidth = 2; c.setLineDash(s.dash || []);
        c.beginPath(); c.moveTo(x, 9); c.lineTo(x + 16, 9); c.stroke(); c.setLineDash([]);
        c.fillStyle = "#2c3543"; c.fillText(s.label, x + 19, 9);
        x += 24 + c.measureText(s.label).width;
      }
    }
  }
  // chart points: (t, N, T, N measured, T measured, f_d, lambda_d)
  const chartN = new StripChart($("chart-n"), "normal force [N]", [
    { label: "N true", color: "#d62728", index: 1 },
    { label: "N measured", color: "#1f77b4", index: 3, dash: [4, 3] },
    { label: "set-point f_d", color: "#222", index: 5, dash: [2, 3], width: 1.2 }]);
  const chartT = new StripChart($("chart-t"), "tangent force [N]", [
    { label: "T true", color: "#2ca02c", index: 2 },
    { label: "T measured", color: "#9467bd", index: 4, dash: [4, 3] },
    { label: "set-point λ_d", color: "#222", index: 6, dash: [2, 3], width: 1.2 }]);
  state.charts = [chartN, chartT];
  window.addEventListener("resize", () => { chartN.resize(); chartT.resize(); });

  // --- the controls ------------------------------------------------------------------------------------
  function post(body) {
    return fetch("/control", {
      method: "POST", headers: { "Content-Type": "application/json", "Authorization": "token " + token },
      body: JSON.stringify(body), credentials: "omit", cache: "no-store",
    }).then((r) => r.json().then((j) => {
      if (!r.ok) showError(j.error || ("HTTP " + r.status)); else state.lastPost = body;
      return j;
    })).catch((e) => showError(String(e)));
  }
  function fmt(f, v) {
    if (v === null || v === undefined) return "–";
    if (Array.isArray(v)) v = v.reduce((a, b) => a + b, 0) / v.length;
    if (f.unit === "Pa") return (v >= 1e5 ? (v / 1000).toFixed(0) : (v / 1000).toPrecision(3)) + " kPa";
    if (f.unit === "m") return (v * 1000).toFixed(1) + " mm";
    const s = Math.abs(v) >= 100 ? v.toFixed(0) : v.toPrecision(3);
    return s + (f.unit ? " " + f.unit : "");
  }
  const frameKey = { f_n_des: "f_n_des_set", f_t_des: "f_t_des_set" };
  const sliders = {};
  for (const f of cfg.schema) {
    if (f.kind !== "number") continue;
    const box = document.createElement("div");
    box.className = "slider";
    const top = document.createElement("div"); top.className = "top";
    const name = document.createElement("label"); name.className = "name"; name.textContent = f.label;
    name.htmlFor = "ctl-" + f.name;
    const val = document.createElement("span"); val.className = "value"; val.id = "val-" + f.name;
    top.append(name, val);
    const input = document.createElement("input");
    input.type = "range"; input.id = "ctl-" + f.name; input.dataset.field = f.name;
    const steps = 1000;
    input.min = 0; input.max = steps; input.step = 1;
    const toValue = (pos) => f.log ? f.low * Math.pow(f.high / f.low, pos / steps) : f.low + (f.high - f.low) * pos / steps;
    const toPos = (v) => Math.round(f.log ? steps * Math.log(v / f.low) / Math.log(f.high / f.low) : steps * (v - f.low) / (f.high - f.low));
    const snap = (v) => (f.step > 0 ? Math.round(v / f.step) * f.step : v);
    const ends = document.createElement("div"); ends.className = "ends";
    const lo = document.createElement("span"); lo.textContent = fmt(f, f.low);
    const hi = document.createElement("span"); hi.textContent = fmt(f, f.high);
    ends.append(lo, hi);
    box.append(top, input, ends);
    $("sliders").append(box);
    const s = { f, input, val, busyUntil: 0, lastSent: 0, timer: null, toValue, toPos, snap };
    sliders[f.name] = s;
    const send = () => {
      const v = Math.min(f.high, Math.max(f.low, snap(toValue(Number(input.value)))));
      val.textContent = fmt(f, v);
      s.lastSent = performance.now();
      post({ [f.name]: v });
    };
    input.addEventListener("input", () => {
      s.busyUntil = performance.now() + 1500;
      val.textContent = fmt(f, snap(toValue(Number(input.value))));
      if (performance.now() - s.lastSent > 120) send();
      else { clearTimeout(s.timer); s.timer = setTimeout(send, 130); }
    });
    input.addEventListener("change", () => { s.busyUntil = performance.now() + 1500; clearTimeout(s.timer); send(); });
  }
  function syncSliders(m) {
    const now = performance.now();
    for (const name in sliders) {
      const s = sliders[name];
      let v = m[frameKey[name] || name];
      if (v === undefined || v === null) continue;
      if (Array.isArray(v)) v = v.reduce((a, b) => a + b, 0) / v.length;
      if (now < s.busyUntil || document.activeElement === s.input && now < s.busyUntil + 500) continue;
      s.input.value = s.toPos(v);
      s.val.textContent = fmt(s.f, v);
    }
  }
  const sel = $("ctl-controller");
  const ctlField = cfg.schema.find((f) => f.name === "controller");
  for (const c of ctlField.choices) { const o = document.createElement("option"); o.value = c; o.textContent = c; sel.append(o); }
  let selBusyUntil = 0;
  sel.addEventListener("change", () => { selBusyUntil = performance.now() + 1500; post({ controller: sel.value }); });
  let paused = false;
  $("btn-pause").addEventListener("click", () => post({ pause: !paused }));
  $("btn-reset").addEventListener("click", () => post({ reset: true }));
  $("btn-push-down").addEventListener("click", () => post({ push: [0, 0, -2] }));
  $("btn-push-side").addEventListener("click", () => post({ push: [2, 0, 0] }));
  $("subtitle").textContent = `${cfg.robot} · ${cfg.scenario} scenario · dt = ${cfg.dt * 1000} ms`;

  let errorTimer = null;
  function showError(text, sticky) {
    const el = $("error");
    el.textContent = text;
    el.hidden = !text;
    clearTimeout(errorTimer);
    if (text && !sticky) errorTimer = setTimeout(() => { el.hidden = true; }, 6000);
  }

  // --- frames ------------------------------------------------------------------------------------------
  function onFrame(m) {
    state.last = m;
    if (state.epoch !== m.epoch) { chartN.clear(); chartT.clear(); state.epoch = m.epoch; }
    chartN.push(m.chart); chartT.push(m.chart);
    $("ro-t").textContent = m.t.toFixed(2);
    $("ro-rtf").textContent = m.paused ? "paused" : (m.realtime_factor || 0).toFixed(2);
    $("ro-contact").textContent = m.contact_state + (m.pushing ? " · pushed" : "");
    $("ro-controller").textContent = m.controller;
    paused = !!m.paused;
    const pb = $("btn-pause");
    pb.textContent = paused ? "Resume" : "Pause";
    pb.classList.toggle("on", paused);
    if (performance.now() > selBusyUntil) sel.value = m.controller;
    syncSliders(m);
    if (m.error) showError("stopped: " + m.error + " — press Reset", true);
    else if ($("error").textContent.startsWith("stopped:")) showError("");
  }
  function draw() {
    chartN.draw(); chartT.draw();
    requestAnimationFrame(draw);
  }
  requestAnimationFrame(draw);

  function connect() {
    const ws = new WebSocket(`ws://${location.host}/ws?token=${encodeURIComponent(token)}`);
    ws.binaryType = "arraybuffer";
    ws.onopen = () => { state.connected = true; const l = $("link"); l.textContent = "live"; l.className = "status ok"; };
    ws.onmessage = (ev) => {
      state.messages += 1;
      if (typeof ev.data === "string") {
        const m = JSON.parse(ev.data);
        if (m.type === "frame") onFrame(m);
        else if (m.type === "hello") state.gotScene = false;
      } else {
        handleBundle(ev.data);
        if (state.gotScene) state.frames += 1; else state.gotScene = true; // the first: the whole scene
      }
    };
    ws.onclose = () => {
      state.connected = false;
      const l = $("link"); l.textContent = "disconnected (softtip live stopped?) — retrying"; l.className = "status bad";
      setTimeout(connect, 2000);
    };
  }
  connect();
})();
