import { useEffect, useRef } from "react";
import uPlot from "uplot";

export interface LineChartProps {
  xs: number[];
  ys: number[];
  xLabel: string;
  yLabel: string;
  seriesLabel: string;
  height: number;
  color: string;
  testId: string;
  /** Draw points only (e.g. one value per trial). */
  points?: boolean;
  ariaLabel: string;
  /** Fixed x range (e.g. 0.5 .. trials_total + 0.5); default: fit the data. */
  xRange?: [number, number];
  /** Whole-number x ticks only (trial numbers). */
  integerX?: boolean;
  /** More series on the same axes (e.g. the reference beside the actual movement). */
  extra?: { label: string; ys: number[]; color: string; dash?: boolean }[];
}

/** A small uPlot line chart; `data-points` on the container = number of points drawn.
 *
 * The plot is built again when a label or the style changes (e.g. the error unit,
 * known once the session process has started), and only fed new data otherwise. */
export default function LineChart(props: LineChartProps) {
  const { xs, ys, height, testId, ariaLabel } = props;
  const { xLabel, yLabel, seriesLabel, color, points, integerX } = props;
  const holder = useRef<HTMLDivElement>(null);
  const plot = useRef<uPlot | null>(null);
  const extra = props.extra ?? [];
  const extraKey = extra.map((e) => `${e.label}|${e.color}|${e.dash ? 1 : 0}`).join(",");
  const data: uPlot.AlignedData = [xs, ys, ...extra.map((e) => e.ys)];
  const latest = useRef<uPlot.AlignedData>(data);
  latest.current = data;
  const extraRef = useRef(extra);
  extraRef.current = extra;
  const xRange = useRef(props.xRange);
  xRange.current = props.xRange;

  useEffect(() => {
    const el = holder.current;
    if (!el) return;
    // the labelled ticks of each axis, counted for the tests (data-x-ticks, data-y-ticks)
    const ticks =
      (axis: "x" | "y") =>
      (_u: uPlot, splits: number[]): string[] => {
        el.dataset[axis === "x" ? "xTicks" : "yTicks"] = String(splits.length);
        return splits.map((v) => (Number.isInteger(v) ? String(v) : String(Number(v.toPrecision(4)))));
      };
    const options: uPlot.Options = {
      width: Math.max(200, el.clientWidth),
      height,
      scales: {
        x: {
          time: false,
          range: (_u, min, max) => xRange.current ?? [min, max],
        },
        // a constant series (e.g. an unused joint) gets a narrow band around its value,
        // not uPlot's 0..100 for zero
        y: {
          range: (_u, min, max) =>
            min === max
              ? [min - (Math.abs(min) || 1) * 0.1, max + (Math.abs(max) || 1) * 0.1]
              : uPlot.rangeNum(min, max, 0.1, true),
        },
      },
      legend: { show: true },
      cursor: { drag: { x: false, y: false } },
      axes: [
        {
          label: xLabel,
          stroke: "#1f2933",
          grid: { stroke: "#e4e7eb" },
          space: 40, // at least 3 labelled ticks on a narrow chart
          values: ticks("x"),
          ...(integerX ? { incrs: [1, 2, 5, 10, 20, 50, 100] } : {}),
        },
        { label: yLabel, stroke: "#1f2933", grid: { stroke: "#e4e7eb" }, size: 60, space: 20, values: ticks("y") },
      ],
      series: [
        { label: xLabel },
        {
          label: seriesLabel,
          stroke: color,
          width: 2,
          points: points ? { show: true, size: 7, fill: color } : { show: false },
        },
        ...extraRef.current.map((e) => ({
          label: e.label,
          stroke: e.color,
          width: 2,
          dash: e.dash ? [6, 4] : undefined,
          points: { show: false },
        })),
      ],
    };
    const u = new uPlot(options, latest.current, el);
    plot.current = u;
    const ro = new ResizeObserver(() => {
      u.setSize({ width: Math.max(200, el.clientWidth), height });
    });
    ro.observe(el);
    return () => {
      ro.disconnect();
      u.destroy();
      plot.current = null;
    };
  }, [height, xLabel, yLabel, seriesLabel, color, points, integerX, extraKey]);

  const [lo, hi] = props.xRange ?? [Number.NaN, Number.NaN];
  useEffect(() => {
    plot.current?.setData(latest.current);
  }, [xs, ys, lo, hi, props.extra]);

  return (
    <figure className="chart" aria-label={ariaLabel}>
      <div ref={holder} data-testid={testId} data-points={xs.length} />
    </figure>
  );
}
