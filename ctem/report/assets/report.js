/* ctem report: the frame viewer of a trial page (timeline, thumbnails, layer toggles, arrow keys).
   Our own code, no library. Data: <script id="ctem-data" type="application/json"> written by ctem report,
   read with JSON.parse (never evaluated); text from data is set with textContent only. The pages' Content
   Security Policy allows no inline script or style: sizes come from data-* attributes and are set here. */
(function () {
  "use strict";
  var el = document.getElementById("ctem-data");
  if (!el) { window.CTEM = { references: function () { return []; } }; return; }
  var D = JSON.parse(el.textContent);
  if (D.kind !== "trial") { window.CTEM = { references: function () { return []; } }; return; }

  var frames = D.frames, shown = D.shown, n = frames.length;
  var posOf = new Map();
  frames.forEach(function (f, i) { posOf.set(f, i); });
  var shownAt = new Map();
  shown.forEach(function (f, i) { shownAt.set(f, i); });
  var keys = new Set(D.keys);
  var has = {};
  Object.keys(D.layers).forEach(function (name) { has[name] = new Set(D.layers[name].frames); });
  var stage = document.getElementById("stage");
  var sw = Number(stage.dataset.width), sh = Number(stage.dataset.height), smax = Number(stage.dataset.maxWidth);
  if (sw > 0 && sh > 0) stage.style.aspectRatio = sw + " / " + sh;
  if (smax > 0) stage.style.maxWidth = smax + "px";
  var imgs = Array.prototype.slice.call(stage.querySelectorAll("img.layer"));
  var boxes = Array.prototype.slice.call(document.querySelectorAll("#toggles input[data-layer]"));
  var title = document.getElementById("frame-title");
  var info = document.getElementById("frame-info");
  var strip = document.getElementById("strip");
  var cursor = document.getElementById("tl-cursor");
  var svg = document.getElementById("timeline");
  var readout = document.getElementById("tl-readout");
  var on = {};
  var current = null;
  var thumbOf = new Map();
  Array.prototype.forEach.call(strip.querySelectorAll("a.thumb"), function (a) {
    thumbOf.set(Number(a.dataset.frame), a);
  });

  function pad(f) { return String(f).padStart(6, "0"); }
  function url(name, f) { var L = D.layers[name]; return L.dir + "/" + pad(f) + "." + L.ext; }
  function num(v) { return v === null || v === undefined ? "–" : Number(v).toFixed(3); }

  function nearestShown(f) {
    if (!shown.length) return null;
    var lo = 0, hi = shown.length - 1;
    if (f <= shown[0]) return shown[0];
    if (f >= shown[hi]) return shown[hi];
    while (hi - lo > 1) {
      var mid = (lo + hi) >> 1;
      if (shown[mid] <= f) lo = mid; else hi = mid;
    }
    return f - shown[lo] <= shown[hi] - f ? shown[lo] : shown[hi];
  }

  function values(f) {
    var i = posOf.get(f), out = [];
    var names = { coverage: "coverage", confidence: "confidence", contested: "contested", doubt: "doubt",
                  accuracy: "accuracy vs truth" };
    Object.keys(names).forEach(function (k) {
      var s = D.series[k];
      if (s && s[i] !== null && s[i] !== undefined) out.push(names[k] + " " + num(s[i]));
    });
    return out;
  }

  function x(pos) {
    var t = D.timeline, pw = t.width - t.left - t.right;
    return t.left + (n > 1 ? pw * pos / (n - 1) : pw / 2);
  }

  function render() {
    var f = current, absent = [];
    imgs.forEach(function (img) {
      var name = img.dataset.layer, here = has[name].has(f);
      if (here && on[name]) {
        var u = url(name, f);
        if (img.getAttribute("src") !== u) img.setAttribute("src", u);
        img.classList.add("on");
      } else {
        img.classList.remove("on");
      }
      if (!here && on[name]) absent.push(name);
    });
    boxes.forEach(function (b) {
      b.parentNode.classList.toggle("absent", !has[b.dataset.layer].has(f));
    });
    stage.dataset.frame = String(f);
    stage.dataset.layers = imgs.filter(function (i) { return i.classList.contains("on"); })
      .map(function (i) { return i.dataset.layer; }).join(" ");
    var note = stage.querySelector(".absent-note");
    if (absent.length) {
      if (!note) { note = document.createElement("div"); note.className = "absent-note"; stage.appendChild(note); }
      note.textContent = "this frame has no " + absent.join(", ");
    } else if (note) {
      note.remove();
    }
  }

  function show(f, scroll) {
    f = nearestShown(Number(f));
    if (f === null) return;
    var prev = thumbOf.get(current);
    if (prev) prev.classList.remove("current");
    current = f;
    var a = thumbOf.get(f);
    if (a) {
      a.classList.add("current");
      if (scroll !== false) {
        var left = a.offsetLeft - strip.offsetLeft, right = left + a.offsetWidth;
        if (left < strip.scrollLeft || right > strip.scrollLeft + strip.clientWidth) {
          strip.scrollLeft = Math.max(0, left - strip.clientWidth / 2 + a.offsetWidth / 2);
        }
      }
    }
    title.textContent = "frame " + pad(f) + " (" + (shownAt.get(f) + 1) + " of " + shown.length + ")";
    var parts = [];
    if (keys.has(f)) parts.push("key frame");
    info.textContent = parts.concat(values(f)).join(" · ");
    if (cursor) {
      var cx = x(posOf.get(f));
      cursor.setAttribute("x1", cx); cursor.setAttribute("x2", cx);
    }
    render();
    if (history.replaceState) history.replaceState(null, "", "#f=" + f);
  }

  function step(d) {
    var i = shownAt.get(current);
    var j = Math.min(shown.length - 1, Math.max(0, i + d));
    if (j !== i) show(shown[j]);
  }

  boxes.forEach(function (b) {
    on[b.dataset.layer] = b.checked;
    b.addEventListener("change", function () { on[b.dataset.layer] = b.checked; render(); });
  });
  imgs.forEach(function (img) {
    if (img.dataset.layer === "color") {
      img.addEventListener("load", function () {
        if (img.naturalWidth) stage.style.aspectRatio = img.naturalWidth + " / " + img.naturalHeight;
      });
    }
  });
  document.addEventListener("click", function (e) {
    var a = e.target.closest ? e.target.closest("a[data-frame]") : null;
    if (!a) return;
    e.preventDefault();
    show(Number(a.dataset.frame));
    if (!a.classList.contains("thumb")) document.getElementById("viewer").scrollIntoView({ block: "start" });
  });
  document.getElementById("prev").addEventListener("click", function () { step(-1); });
  document.getElementById("next").addEventListener("click", function () { step(1); });
  document.addEventListener("keydown", function (e) {
    if (e.altKey || e.ctrlKey || e.metaKey) return;
    if (e.key === "ArrowRight") { step(1); e.preventDefault(); }
    else if (e.key === "ArrowLeft") { step(-1); e.preventDefault(); }
  });

  function posAt(e) {
    var pt = svg.createSVGPoint();
    pt.x = e.clientX; pt.y = e.clientY;
    var p = pt.matrixTransform(svg.getScreenCTM().inverse());
    var t = D.timeline, pw = t.width - t.left - t.right;
    var i = n > 1 ? Math.round((p.x - t.left) / pw * (n - 1)) : 0;
    return Math.min(n - 1, Math.max(0, i));
  }
  if (svg) {
    svg.addEventListener("mousemove", function (e) {
      var f = frames[posAt(e)];
      var parts = ["frame " + f];
      if (keys.has(f)) parts.push("key frame");
      readout.textContent = parts.concat(values(f)).join(" · ");
    });
    svg.addEventListener("click", function (e) { show(frames[posAt(e)]); });
  }

  window.CTEM = {
    show: show,
    current: function () { return current; },
    references: function () {
      var out = [];
      shown.forEach(function (f) { out.push(D.thumbs.dir + "/" + pad(f) + "." + D.thumbs.ext); });
      Object.keys(D.layers).forEach(function (name) {
        D.layers[name].frames.forEach(function (f) { out.push(url(name, f)); });
      });
      return out;
    }
  };
  var m = /^#f=(\d+)$/.exec(location.hash);
  show(m ? Number(m[1]) : shown[0], true);
})();
