// dualarm run report: the 3D cell, its animation and the linked time plots.
// The page's data is the JSON element #report-data; numbers only reach
// the plots, and every text the page shows was escaped when it was written.
(function () {
  "use strict";
  var D = JSON.parse(document.getElementById("report-data").textContent);
  var A = D.scene, S = D.series;
  var frameT = A.t, nFrames = frameT.length, tEnd = frameT[nFrames - 1];
  var runNames = Object.keys(A.runs);
  var state = { run: runNames[0], frame: 0, t: frameT[0], playing: false, speed: 1, wall0: 0, sim0: 0 };
  var el = function (id) { return document.getElementById(id); };
  var sceneDiv = el("scene"), slider = el("slider"), playBtn = el("play"), speedSel = el("speed"), runSel = el("run");
  var timeOut = el("time");

  function xyz(flat, n) { // flat [x0,y0,z0,x1,...] -> [[x..],[y..],[z..]]
    var x = [], y = [], z = [];
    for (var i = 0; i < n; i++) { x.push(flat[3 * i]); y.push(flat[3 * i + 1]); z.push(flat[3 * i + 2]); }
    return [x, y, z];
  }
  function moving(run, k) {
    var R = A.runs[run];
    return [xyz(R.master[k], R.master[k].length / 3), xyz(R.slave[k], R.slave[k].length / 3),
            xyz(R.torch[k], 2), xyz(R.laser[k], 2)];
  }
  function line3(p, name, color, width, extra) {
    var tr = { type: "scatter3d", mode: "lines", x: p[0], y: p[1], z: p[2], name: name,
               line: { color: color, width: width }, hoverinfo: "skip" };
    for (var k in extra) tr[k] = extra[k];
    return tr;
  }
  function sceneTraces(run) {
    var m = moving(run, state.frame), R = A.runs[run];
    var tr = [
      line3(m[0], "master arm", "#1f4e9c", 14, { mode: "lines+markers", marker: { size: 4, color: "#0b2a5b" } }),
      line3(m[1], "slave arm", "#c0392b", 14, { mode: "lines+markers", marker: { size: 4, color: "#6e1a12" } }),
      line3(m[2], "torch", "#222222", 9, {}),
      line3(m[3], "laser line of sight", "#17a34a", 3, {}),
      line3(A.plan, A.plan_label, "#9a9a9a", 6, {})
    ];
    if (R.master_path) tr.push(line3(R.master_path, "master end (actual)", "#1f77b4", 2.5, {}));
    if (R.torch_path) tr.push(line3(R.torch_path, "torch (actual)", "#d62728", 2.5, {}));
    return tr;
  }
  function sceneLayout(view) {
    var b = A.boxes[view];
    return {
      margin: { l: 0, r: 0, t: 0, b: 0 }, height: 540,
      legend: { x: 0.99, xanchor: "right", y: 0.98, bgcolor: "rgba(255,255,255,0.85)" },
      scene: { aspectmode: "cube", camera: { eye: { x: 0.95, y: -1.15, z: 0.5 }, center: { x: 0, y: 0, z: -0.1 } },
               xaxis: { title: { text: "x (m)" }, range: b[0] }, yaxis: { title: { text: "y (m)" }, range: b[1] },
               zaxis: { title: { text: "z (m)" }, range: b[2] } },
      uirevision: view
    };
  }
  var view = "cell", viewSel = el("view");
  var config = { displaylogo: false, responsive: true };
  var plotDivs = [];

  function nearestFrame(t) {
    var lo = 0, hi = nFrames - 1;
    if (t <= frameT[0]) return 0;
    if (t >= frameT[hi]) return hi;
    while (hi - lo > 1) { var mid = (lo + hi) >> 1; if (frameT[mid] <= t) lo = mid; else hi = mid; }
    return (t - frameT[lo] <= frameT[hi] - t) ? lo : hi;
  }
  function fmt(t) { return t.toFixed(3) + " s"; }
  function showFrame(k, t) {
    state.frame = k;
    state.t = (t === undefined) ? frameT[k] : t;
    var m = moving(state.run, k);
    Plotly.restyle(sceneDiv, { x: [m[0][0], m[1][0], m[2][0], m[3][0]], y: [m[0][1], m[1][1], m[2][1], m[3][1]],
                                z: [m[0][2], m[1][2], m[2][2], m[3][2]] }, [0, 1, 2, 3]);
    slider.value = k;
    timeOut.textContent = fmt(state.t) + " / " + fmt(tEnd);
    var tc = frameT[k];
    plotDivs.forEach(function (d) { Plotly.relayout(d, { "shapes[0].x0": tc, "shapes[0].x1": tc }); });
  }
  function seek(t) { pause(); showFrame(nearestFrame(t), Math.min(Math.max(t, frameT[0]), tEnd)); }
  function tick(now) {
    if (!state.playing) return;
    var t = state.sim0 + state.speed * (now - state.wall0) / 1000;
    if (t >= tEnd) { showFrame(nFrames - 1, tEnd); pause(); return; }
    var k = nearestFrame(t);
    if (k !== state.frame) showFrame(k, t); else { state.t = t; }
    requestAnimationFrame(tick);
  }
  function play() {
    if (state.playing) return;
    if (state.frame >= nFrames - 1) showFrame(0);
    state.playing = true; state.wall0 = performance.now(); state.sim0 = frameT[state.frame];
    playBtn.textContent = "\u23F8 pause";
    requestAnimationFrame(tick);
  }
  function pause() {
    state.playing = false; playBtn.textContent = "\u25B6 play";
  }

  function resolve(trace) { // x and y name series of the shared table
    var t = {};
    for (var k in trace) t[k] = trace[k];
    t.x = S[trace.x]; t.y = S[trace.y];
    return t;
  }
  function linkZoom(src) {
    src.on("plotly_relayout", function (ev) {
      var r0 = ev["xaxis.range[0]"], r1 = ev["xaxis.range[1]"], auto = ev["xaxis.autorange"];
      if (r0 === undefined && !auto) return;
      plotDivs.forEach(function (d) {
        if (d === src) return;
        var upd = auto ? { "xaxis.autorange": true } : { "xaxis.range": [r0, r1] };
        Plotly.relayout(d, upd);
      });
    });
    src.on("plotly_click", function (ev) { if (ev.points && ev.points.length) seek(ev.points[0].x); });
  }

  var ready = [Plotly.newPlot(sceneDiv, sceneTraces(state.run), sceneLayout(view), config)];
  D.plots.forEach(function (p) {
    var d = el(p.id);
    plotDivs.push(d);
    ready.push(Plotly.newPlot(d, p.data.map(resolve), p.layout, config).then(linkZoom));
  });

  slider.max = nFrames - 1; slider.value = 0;
  slider.addEventListener("input", function () { pause(); showFrame(parseInt(slider.value, 10)); });
  playBtn.addEventListener("click", function () { if (state.playing) pause(); else play(); });
  speedSel.addEventListener("change", function () {
    var t = state.t; state.speed = parseFloat(speedSel.value);
    if (state.playing) { state.wall0 = performance.now(); state.sim0 = t; }
  });
  state.speed = parseFloat(speedSel.value);
  runNames.forEach(function (n) { var o = document.createElement("option"); o.value = n; o.textContent = n; runSel.appendChild(o); });
  runSel.addEventListener("change", function () {
    state.run = runSel.value;
    Plotly.react(sceneDiv, sceneTraces(state.run), sceneLayout(view), config);
  });
  viewSel.addEventListener("change", function () {
    view = viewSel.value;
    Plotly.react(sceneDiv, sceneTraces(state.run), sceneLayout(view), config);
  });
  Array.prototype.forEach.call(document.querySelectorAll("button[data-t]"), function (b) {
    b.addEventListener("click", function () { seek(parseFloat(b.getAttribute("data-t"))); sceneDiv.scrollIntoView({ block: "center" }); });
  });

  Promise.all(ready).then(function () {
    showFrame(0);
    document.body.setAttribute("data-ready", "1");
  });
  // for the browser tests and for a user's console: the animation's state
  window.dualarmReport = {
    time: function () { return state.t; }, frame: function () { return state.frame; },
    frameTime: function () { return frameT[state.frame]; }, playing: function () { return state.playing; },
    seek: seek, play: play, pause: pause, frames: nFrames, endTime: tEnd
  };
})();
