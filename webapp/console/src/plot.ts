// Plots with uPlot. LivePlot: reference vs measured angle of both links, fed
// by /api/live states (20 Hz); messages only append to arrays, and drawing is
// batched into one setData per animation frame, so a burst of messages never
// costs more than one redraw and the main thread stays free.
import uPlot from "uplot";
import { perf } from "./perf";
import { t } from "./i18n";

export const COLORS = { femur: "#2563eb", tibia: "#059669" };

function sized(el: HTMLElement, height: number): { width: number; height: number } {
  return { width: Math.max(280, el.clientWidth - 4), height };
}

function follow(el: HTMLElement, plot: uPlot, height: number): ResizeObserver {
  const observer = new ResizeObserver(() => plot.setSize(sized(el, height)));
  observer.observe(el);
  return observer;
}

export class LivePlot {
  private plot: uPlot;
  private data: number[][] = [[], [], [], [], []];
  private t0: number | null = null;
  private dirty = false;
  private frame = 0;
  private observer: ResizeObserver;

  constructor(private el: HTMLElement, private windowS = 60, private height = 260) {
    const series = (label: string, color: string, dash?: number[]) => ({ label, stroke: color, width: 2, dash, points: { show: false } });
    this.plot = new uPlot({
      ...sized(el, height),
      scales: { x: { time: false } },
      axes: [{ label: "s" }, { label: "°" }],
      legend: { live: false },
      series: [
        {},
        series(`${t("femur_short")} ${t("ref")}`, COLORS.femur, [6, 4]),
        series(`${t("femur_short")} ${t("measured")}`, COLORS.femur),
        series(`${t("tibia_short")} ${t("ref")}`, COLORS.tibia, [6, 4]),
        series(`${t("tibia_short")} ${t("measured")}`, COLORS.tibia),
      ],
    }, this.data as uPlot.AlignedData, el);
    this.observer = follow(el, this.plot, height);
  }

  clear(): void {
    this.data = [[], [], [], [], []];
    this.t0 = null;
    this.schedule();
  }

  /** A state record from /api/live. */
  push(state: any): void {
    if (!state.femur || !state.tibia) return;
    perf.liveStates += 1;
    const now = state.gateway_time_s as number;
    if (this.t0 === null) this.t0 = now;
    const x = now - this.t0;
    const d = this.data;
    d[0].push(x);
    d[1].push(state.femur.reference_deg); d[2].push(state.femur.position_deg);
    d[3].push(state.tibia.reference_deg); d[4].push(state.tibia.position_deg);
    let drop = 0;
    while (drop < d[0].length && d[0][drop] < x - this.windowS) drop++;
    if (drop > 64) d.forEach((s) => s.splice(0, drop));  // trim in chunks, not per message
    this.schedule();
  }

  private schedule(): void {
    if (this.dirty) return;
    this.dirty = true;
    this.frame = requestAnimationFrame(() => {
      this.dirty = false;
      const d = this.data;
      const x = d[0];
      const last = x.length ? x[x.length - 1] : 0;
      const began = performance.now();
      this.plot.batch(() => {
        this.plot.setData(d as uPlot.AlignedData, false);
        this.plot.setScale("x", { min: Math.max(0, last - this.windowS), max: Math.max(10, last) });
      });
      const took = performance.now() - began;
      perf.plotDraws += 1;
      perf.plotDrawMsMax = Math.max(perf.plotDrawMsMax, took);
      perf.plotDrawMsTotal += took;
    });
  }

  destroy(): void {
    cancelAnimationFrame(this.frame);
    this.observer.disconnect();
    this.plot.destroy();
  }
}

/** Range of motion reached per session: one point per session and link. */
export function historyPlot(el: HTMLElement, sessions: number[], femur: (number | null)[], tibia: (number | null)[]): () => void {
  const height = 220;
  const line = (label: string, color: string) => ({ label, stroke: color, width: 2, points: { show: true, size: 8, fill: color } });
  const plot = new uPlot({
    ...sized(el, height),
    scales: { x: { time: false } },
    axes: [{ label: t("session"), incrs: [1, 2, 5, 10, 20, 50] }, { label: "°" }],
    legend: { live: false },
    series: [{ label: t("session") },
             line(t("max_reached", { link: t("femur_short") }), COLORS.femur),
             line(t("max_reached", { link: t("tibia_short") }), COLORS.tibia)],
  }, [sessions, femur, tibia] as uPlot.AlignedData, el);
  const observer = follow(el, plot, height);
  return () => { observer.disconnect(); plot.destroy(); };
}
