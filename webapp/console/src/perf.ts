// Main-thread health, read by the browser tests and bench/console: every long
// task (PerformanceObserver "longtask": > 50 ms) and the largest gap between
// animation frames while the live plot runs, and what the plot's own redraws
// cost (so a long task can be told from the plot's work).
export interface Perf {
  longTasks: { start: number; duration: number }[];
  maxFrameGapMs: number;
  frames: number;
  liveStates: number;
  plotDraws: number;
  plotDrawMsMax: number;
  plotDrawMsTotal: number;
  reset(): void;
}

export const perf: Perf = {
  longTasks: [], maxFrameGapMs: 0, frames: 0, liveStates: 0, plotDraws: 0, plotDrawMsMax: 0, plotDrawMsTotal: 0,
  reset() {
    this.longTasks = []; this.maxFrameGapMs = 0; this.frames = 0; this.liveStates = 0; this.plotDraws = 0;
    this.plotDrawMsMax = 0; this.plotDrawMsTotal = 0;
  },
};
(window as any).__rehapPerf = perf;

try {
  new PerformanceObserver((list) => {
    for (const e of list.getEntries()) perf.longTasks.push({ start: e.startTime, duration: e.duration });
  }).observe({ type: "longtask", buffered: true });
} catch { /* a browser without longtask timing: the frame gaps still tell */ }

let last = 0;
function frame(now: number): void {
  if (last && document.visibilityState === "visible") perf.maxFrameGapMs = Math.max(perf.maxFrameGapMs, now - last);
  last = now;
  perf.frames += 1;
  requestAnimationFrame(frame);
}
requestAnimationFrame(frame);
document.addEventListener("visibilitychange", () => { last = 0; });
