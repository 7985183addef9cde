// The dashboard's own strings: one catalogue per language (en.json is complete).
// Labels that come from the station declarations (metric labels, units) arrive as data.
import i18n from "i18next";
import { initReactI18next } from "react-i18next";
import en from "./en.json";

void i18n.use(initReactI18next).init({
  resources: { en: { translation: en } },
  lng: "en",
  fallbackLng: "en",
  interpolation: { escapeValue: false }, // React escapes
});

export default i18n;
