// A small SVG x-y plot (equal axes) for paths in a plane: a target and an actual trace;
// its series type and legend serve the stations' other SVG plots too.
import i18n from "../i18n";

export interface XYSeries {
  label: string;
  xs: number[];
  ys: number[];
  color: string;
  dashed?: boolean;
}

/** The series' labels in their colours, dashed ones marked "- -" (a plot's caption). */
export function SeriesLegend({ series, className }: { series: XYSeries[]; className: string }) {
  return (
    <figcaption className={className}>
      {series.map((s) => (
        <span key={s.label} style={{ marginRight: "1em" }}>
          {/* a line sample in the series' colour; the label keeps the text colour (contrast) */}
          <span
            aria-hidden="true"
            style={{
              display: "inline-block",
              width: "1.6em",
              marginRight: "0.3em",
              verticalAlign: "middle",
              borderTop: `3px ${s.dashed ? "dashed" : "solid"} ${s.color}`,
            }}
          />
          {s.label}
        </span>
      ))}
    </figcaption>
  );
}

export default function XYPlot({
  series,
  unit,
  testId,
  ariaLabel,
  size = 260,
}: {
  series: XYSeries[];
  unit: string;
  testId: string;
  ariaLabel: string;
  size?: number;
}) {
  const all = series.flatMap((s) => s.xs.map((x, i) => [x, s.ys[i] ?? Number.NaN] as const));
  const finite = all.filter(([x, y]) => Number.isFinite(x) && Number.isFinite(y));
  const pad = 16;
  let minX = Math.min(...finite.map((p) => p[0]));
  let maxX = Math.max(...finite.map((p) => p[0]));
  let minY = Math.min(...finite.map((p) => p[1]));
  let maxY = Math.max(...finite.map((p) => p[1]));
  if (!finite.length) [minX, maxX, minY, maxY] = [0, 1, 0, 1];
  const span = Math.max(maxX - minX, maxY - minY, 1e-6);
  const cx = (minX + maxX) / 2;
  const cy = (minY + maxY) / 2;
  const scale = (size - 2 * pad) / span;
  const px = (x: number) => size / 2 + (x - cx) * scale;
  const py = (y: number) => size / 2 - (y - cy) * scale;
  return (
    <figure className="chart xy" aria-label={ariaLabel}>
      <svg
        width={size}
        height={size}
        viewBox={`0 0 ${size} ${size}`}
        data-testid={testId}
        data-points={series.reduce((n, s) => n + s.xs.length, 0)}
        role="img"
        aria-label={ariaLabel}
      >
        <rect x={0} y={0} width={size} height={size} fill="#fff" stroke="#e4e7eb" />
        {series.map((s) => (
          <polyline
            key={s.label}
            fill="none"
            stroke={s.color}
            strokeWidth={s.dashed ? 1.5 : 2}
            strokeDasharray={s.dashed ? "5 4" : undefined}
            points={s.xs
              .map((x, i) => {
                const y = s.ys[i] ?? Number.NaN;
                return Number.isFinite(x) && Number.isFinite(y) ? `${px(x)},${py(y)}` : "";
              })
              .filter(Boolean)
              .join(" ")}
          />
        ))}
        <text x={pad} y={size - 4} fontSize={11} fill="#52606d">
          {i18n.t("plots.across", { span: span.toFixed(1), unit })}
        </text>
      </svg>
      <SeriesLegend series={series} className="muted" />
    </figure>
  );
}
