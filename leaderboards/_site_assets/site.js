// Draws the figures a page lists in its <script id="figures"> (written by adpo_bench/report/figures.py).
"use strict";
(function () {
  const spec = JSON.parse(document.getElementById("figures").textContent);
  for (const figure of spec.figures) {
    const element = document.getElementById(figure.id);
    Plotly.newPlot(element, figure.data, figure.layout, spec.config);
    element.on("plotly_click", function (event) {
      const meta = event.points.length ? event.points[0].data.meta : null;
      if (meta && meta.href) {
        window.location.href = meta.href;
      }
    });
  }
})();
