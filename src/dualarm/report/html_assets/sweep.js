// dualarm sweep report: the sweep's figures as plotly plots.
// The page's data is the JSON element #report-data (figures whose every text
// was escaped when the page was written).
(function () {
  "use strict";
  var D = JSON.parse(document.getElementById("report-data").textContent);
  var config = { displaylogo: false, responsive: true };
  var ready = D.plots.map(function (p) {
    return Plotly.newPlot(document.getElementById(p.id), p.data, p.layout, config);
  });
  Promise.all(ready).then(function () { document.body.setAttribute("data-ready", "1"); });
  // for the browser tests and for a user's console
  window.dualarmSweep = { plots: D.plots.length };
})();
